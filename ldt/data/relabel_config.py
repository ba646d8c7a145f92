"""What `ldt relabel` fits and writes, as plain data: the value function's settings and the new column's name.

Apart from ldt/data/relabel.py so that `ldt relabel --help` shows these defaults without importing torch.
"""

from __future__ import annotations

from dataclasses import dataclass

from ldt.core.errors import ContractError

DEFAULT_COLUMN = "return_to_go_qdt"
RETURN_SCALE = 1000.0  # V is fitted in these units (CarRacing returns are O(1000)), as DT's return tokens


@dataclass
class ValueConfig:
    """The expectile value model fitted on (latent, return-to-go) pairs.

    Args:
        expectile: tau of the loss (0.5 = the mean return from a state; -> 1 the best in the data).
        steps, batch_size, lr: Adam on uniformly drawn frames.
        hidden_size, n_layer: the MLP.
        use_timestep: V sees the step within the episode (t / 1000) beside the latent: with a time limit
            the return still to come depends on the time left, which a frame does not show.
        seed: the initialisation and the frame draws.
    """

    expectile: float = 0.9
    steps: int = 2000
    batch_size: int = 256
    lr: float = 1e-3
    hidden_size: int = 256
    n_layer: int = 2
    use_timestep: bool = True
    seed: int = 0

    def __post_init__(self):
        if not 0.0 < self.expectile < 1.0:
            raise ContractError(f"--expectile must be in (0, 1), got {self.expectile}")
        if self.steps < 1 or self.batch_size < 1 or self.n_layer < 1 or self.hidden_size < 1:
            raise ContractError("--value-steps, batch size, layers and width must be >= 1")


__all__ = ["DEFAULT_COLUMN", "RETURN_SCALE", "ValueConfig"]
