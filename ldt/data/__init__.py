"""The dataset contracts and what reads or edits datasets: `contracts` (features, checks, meta/ldt.json, the
content hash), `frames`, `windows` (latent episodes as K-windows), `columns` (the return-to-go column), `edit`
(merge / split), `relabel` (a value-relabelled return-to-go)."""
