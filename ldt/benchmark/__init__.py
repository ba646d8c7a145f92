"""The multi-seed benchmark: `plan`, `presets`, `cells` (with `attempts`), `data`, `state`, `report`,
`statistics`, and the paper-scale study (`study*`)."""
