"""`ldt train mopo`: MOPO (Yu et al. 2020) in ldt's world model: an actor-critic on real transitions and on short
rollouts of its own policy in the dream, each dreamt reward penalised by the ensemble's disagreement.

Every `rollout_every` updates (and before the first), `rollouts` dreams branch from real states of the training
data, with their real world-model history (ldt.models.world.dreaming.DreamBatch); the current policy acts
(`sample_action`: SAC's stochastic policy) for `rollout_horizon` steps, with no uncertainty stop (MOPO penalises
instead of stopping, and its short horizon keeps it near the data). A dreamt transition's reward becomes
r - lambda * std(real rewards) * u, u the members' disagreement at that step: the unit `ldt imagine --pessimism`
uses. A dreamt transition's terminal is the model's termination probability, not its p > 0.5 call: the target
r + gamma (1 - p) V(s') is the expected one, and a rare event (the data's terminations are rare) still counts
where the model gives it a probability below one half. The last `retain` rounds form the model buffer; a batch draws `real_ratio` of its rows from the real data
(d3rlpy's own sampler) and the rest from the buffer.

Why ldt writes this: d3rlpy dropped its model-based algorithms (MOPO, COMBO) in 2.0, and none of the libraries
here rolls a policy out in an ldt world model. The updates stay d3rlpy's (`algo.update(batch)`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ldt.core.errors import ContractError

BUFFER = "model_buffer.npz"  # in training_state/: a resume continues from the same dreamt transitions
_KEYS = ("obs", "act", "rew", "next", "term")


def world_model_input(spec: str) -> tuple[object, dict]:
    """(the world model, its provenance record {repo_id, revision, hash}) for `--world-model ID_OR_DIR`."""
    from ldt.data.contracts import folder_hash
    from ldt.hub import resolve_checkpoint
    from ldt.hub.ids import Resolved
    from ldt.models.world.registry import load_world_model

    res = resolve_checkpoint(spec)  # once: the model then loads from the resolved folder
    root = Path(res.root).resolve()
    wm, _ = load_world_model(str(root))
    return wm, Resolved(res.repo_id, root, res.revision, local=res.local).record(folder_hash(root))


class ModelRollouts:
    """MOPO's model buffer: rounds of penalised dreamt transitions, and the mixed batches drawn from it."""

    def __init__(self, config, wm, episodes):
        from ldt.data.transitions import Transitions

        want, got = (config.encoder or {}).get("hash"), (wm.config.encoder or {}).get("hash")
        if want != got:
            raise ContractError(f"the training data's latents are of encoder {str(want)[:12]}…, the world model "
                                f"dreams in those of {str(got)[:12]}…; give a world model trained on these latents")
        if int(wm.config.latent_dim) != int(config.state_dim):
            raise ContractError(f"world model latent dim {wm.config.latent_dim} != the data's {config.state_dim}")
        self.config, self.wm = config, wm
        self.data = Transitions.from_episodes(episodes)
        self.r_scale = float(self.data.r.std()) or 1.0
        self.episodes = sorted(int(e) for e in np.unique(episodes.episode_index))
        self.rounds: list[dict[str, np.ndarray]] = []
        self.pool: dict[str, np.ndarray] = {}  # the rounds joined, made once a round, not once a batch

    def due(self, step: int) -> bool:
        return not self.rounds or step % int(self.config.rollout_every) == 0

    def roll(self, algo) -> dict[str, float]:
        """One round: `rollouts` dreams of `rollout_horizon` steps from real states, the policy acting; kept."""
        from ldt.models.world.dreaming import DreamBatch, branch_points

        c = self.config
        # from np.random's global state (d3rlpy.seed seeds it; the trainer saves and restores it): a resume draws alike
        rng = np.random.default_rng(np.random.randint(2 ** 31))
        eps, offsets = branch_points(self.data, self.episodes, int(c.rollouts), int(self.wm.config.history), rng)
        dreams = DreamBatch(self.wm, self.data, eps, prefix=offsets, max_steps=offsets + int(c.rollout_horizon),
                            stop_uncertainty=float("inf"))
        parts = {k: [] for k in _KEYS}
        raw, penalty = [], []
        while not dreams.done.all():
            live = np.flatnonzero(~dreams.done)
            obs = dreams.latents()[live]
            actions = np.zeros((len(dreams.done), 3), np.float32)
            actions[live] = algo.sample_action(obs)
            res = dreams.step(actions)
            pen = float(c.uncertainty_penalty) * self.r_scale * res["uncertainty"][live]
            raw.append(res["reward"][live])
            penalty.append(pen)
            for k, v in zip(_KEYS, (obs, actions[live], res["reward"][live] - pen, dreams.latents()[live],
                                    res["p_terminated"][live])):
                parts[k].append(np.asarray(v, np.float32))
        self._keep(self.rounds + [{k: np.concatenate(v) for k, v in parts.items()}])
        return {"dream_reward": float(np.concatenate(raw).mean()),
                "dream_penalty": float(np.concatenate(penalty).mean())}

    def _keep(self, rounds: list[dict[str, np.ndarray]]) -> None:
        self.rounds = rounds[-int(self.config.retain):]
        self.pool = {k: np.concatenate([r[k] for r in self.rounds]) for k in _KEYS}

    def buffer(self) -> dict[str, np.ndarray]:
        return self.pool

    def batch(self, data, batch_size: int):
        """A d3rlpy TransitionMiniBatch: `real_ratio` of its rows from `data` (an MDPDataset), the rest dreamt."""
        from d3rlpy.dataset import TransitionMiniBatch

        n_real = int(round(batch_size * float(self.config.real_ratio)))
        real = data.sample_transition_batch(n_real) if n_real else None
        n = batch_size - n_real
        if n == 0:
            return real
        buf = self.pool
        pick = np.random.randint(0, len(buf["obs"]), size=n)
        dreamt = {"observations": buf["obs"][pick], "actions": buf["act"][pick], "rewards": buf["rew"][pick, None],
                  "next_observations": buf["next"][pick], "next_actions": np.zeros_like(buf["act"][pick]),
                  "terminals": buf["term"][pick, None], "intervals": np.ones((n, 1), np.float32)}
        if real is not None:
            dreamt = {k: np.concatenate([getattr(real, k), v]) for k, v in dreamt.items()}  # (all float32)
        return TransitionMiniBatch(**dreamt, transitions=[])

    def save(self, folder: Path, step: int) -> None:
        from ldt.core.atomic import atomic_write

        arrays = {f"{i}_{k}": v for i, r in enumerate(self.rounds) for k, v in r.items()}

        def write(path: Path) -> None:  # through a file object: np.savez would add ".npz" to the temporary name
            with open(path, "wb") as f:
                np.savez(f, step=np.int64(step), **arrays)

        atomic_write(Path(folder) / BUFFER, write)

    def load(self, folder: Path, step: int) -> None:
        """The buffer saved at `step` (the training state's): one from another step (a kill between the two saves)
        would resume on other dreams than the run had, so it is refused by name."""
        path = Path(folder) / BUFFER
        if not path.is_file():
            raise ContractError(f"{path}: missing; a mopo run resumes with its model buffer")
        with np.load(path) as z:
            saved = int(z["step"]) if "step" in z.files else -1
            if saved != int(step):
                raise ContractError(f"{path}: saved at step {saved}, the training state at step {step} (a kill "
                                    "between the two saves?); this run cannot resume exactly: start it again")
            n = len({name.split("_")[0] for name in z.files if name != "step"})
            self._keep([{k: z[f"{i}_{k}"] for k in _KEYS} for i in range(n)])


__all__ = ["BUFFER", "ModelRollouts", "world_model_input"]
