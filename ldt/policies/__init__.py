"""Behaviour policies by spec string: `random`, `pursuit:skill=S`, `ppo:PATH`, `ppo-lstm:PATH`, dt/bc checkpoints."""

from __future__ import annotations

from pathlib import Path

from ldt.policies.base import BehaviourPolicy, clip_action

SPEC_HELP = ("valid policy specs: 'random', 'pursuit:skill=S' (S in [0, 1]), 'ppo:PATH_OR_ID', "
             "'ppo-lstm:PATH_OR_ID', or a dt/bc checkpoint folder or Hub id")


class PolicySpecError(ValueError):
    pass


def _parse_params(text: str, spec: str) -> dict[str, float]:
    params = {}
    for item in filter(None, text.split(",")):
        if "=" not in item:
            raise PolicySpecError(f"bad parameter {item!r} in policy spec {spec!r}: expected key=value")
        key, value = item.split("=", 1)
        try:
            params[key.strip()] = float(value)
        except ValueError:
            raise PolicySpecError(f"bad value {value!r} for {key!r} in policy spec {spec!r}") from None
    return params


def _pursuit_skill(params_text: str, spec: str) -> float:
    params = _parse_params(params_text, spec)
    unknown = set(params) - {"skill"}
    if unknown:
        raise PolicySpecError(f"unknown pursuit parameter(s) {sorted(unknown)} in {spec!r}; {SPEC_HELP}")
    skill = params.get("skill", 1.0)
    if not 0.0 <= skill <= 1.0:
        raise PolicySpecError(f"pursuit skill must be in [0, 1], got {skill} in {spec!r}")
    return skill


def _is_checkpoint_ref(spec: str) -> bool:
    """A folder that exists, or something shaped like a Hub id (namespace/name[@rev])."""
    if Path(spec).exists():
        return True
    name = spec.split("@", 1)[0]
    return ":" not in spec and name.count("/") == 1 and all(name.split("/"))


def make_policy(spec: str, **kwargs) -> BehaviourPolicy:
    """Build a behaviour policy from its spec string; an unknown spec lists the valid ones."""
    scheme, _, rest = spec.partition(":")
    if spec == "random":
        from ldt.policies.random_policy import RandomPolicy

        return RandomPolicy()
    if scheme == "pursuit":
        from ldt.policies.pursuit import PursuitPolicy

        return PursuitPolicy(skill=_pursuit_skill(rest, spec))
    if scheme in ("ppo", "ppo-lstm"):
        if not rest:
            raise PolicySpecError(f"policy spec {spec!r} needs a checkpoint: '{scheme}:PATH_OR_ID'")
        from ldt.policies.sb3_policy import SB3Policy

        return SB3Policy.load(scheme, rest, **kwargs)
    if _is_checkpoint_ref(spec):
        # a dt/bc checkpoint folder or Hub id
        from ldt.policies.latent_policy import load_latent_policy

        return load_latent_policy(spec, **kwargs)
    raise PolicySpecError(f"unknown policy spec {spec!r}; {SPEC_HELP}")


def validate_spec(spec: str) -> None:
    """Cheap syntax check before any work starts (files are checked when the policy loads)."""
    scheme, _, rest = spec.partition(":")
    if spec == "random":
        return
    if scheme == "pursuit":
        _pursuit_skill(rest, spec)
        return
    if scheme in ("ppo", "ppo-lstm") and rest:
        return
    if _is_checkpoint_ref(spec):
        return  # a checkpoint path or Hub id; resolved when loaded
    raise PolicySpecError(f"unknown policy spec {spec!r}; {SPEC_HELP}")


__all__ = ["BehaviourPolicy", "clip_action", "make_policy", "validate_spec", "PolicySpecError", "SPEC_HELP"]
