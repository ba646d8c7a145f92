"""Behaviour policies by spec string: `random`, `pursuit:skill=S`, `ppo:PATH`, `ppo-lstm:PATH`, dt/bc checkpoints.

One table, `SCHEMES`, maps a spec's scheme (the text before `:`) to `(validate, factory)`: `validate_spec`
and `make_policy` both look the spec up there, so a spec that passes the check is one the factory accepts.
A spec with no registered scheme that names a folder or a Hub id is a checkpoint, built by the model type
its config.json records (`ldt.models.registry`), so a newly registered offline model type is evaluable with no edit here.
Each scheme's module is imported by its factory, so a spec loads only its own driver (torch, SB3, lerobot).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from ldt.policies.base import BehaviourPolicy, PolicySpecError, clip_action

SPEC_HELP = ("valid policy specs: 'random', 'pursuit:skill=S' (S in [0, 1]), 'ppo:PATH_OR_ID', "
             "'ppo-lstm:PATH_OR_ID', 'lerobot:PATH_OR_ID' (a LeRobot pretrained policy), or a dt/bc checkpoint "
             "folder or Hub id")


# validate(rest, spec) raises PolicySpecError; factory(rest, spec, **kwargs) -> BehaviourPolicy
Validate = Callable[[str, str], None]
Factory = Callable[..., BehaviourPolicy]
SCHEMES: dict[str, tuple[Validate, Factory]] = {}


def register_scheme(scheme: str, validate: Validate, factory: Factory, replace: bool = False) -> None:
    """Register a behaviour-policy scheme: `SCHEME` or `SCHEME:ARGS` specs are checked and built by this entry."""
    if scheme in SCHEMES and not replace:
        raise ValueError(f"policy scheme {scheme!r} is already registered")
    SCHEMES[scheme] = (validate, factory)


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


def _validate_random(rest: str, spec: str) -> None:
    if spec != "random":
        raise PolicySpecError(f"unknown policy spec {spec!r}; {SPEC_HELP}")


def _make_random(rest: str, spec: str, **_) -> BehaviourPolicy:
    from ldt.policies.random_policy import RandomPolicy

    return RandomPolicy()


def _validate_pursuit(rest: str, spec: str) -> None:
    _pursuit_skill(rest, spec)


def _make_pursuit(rest: str, spec: str, **_) -> BehaviourPolicy:
    from ldt.policies.pursuit import PursuitPolicy

    return PursuitPolicy(skill=_pursuit_skill(rest, spec))


def _validate_sb3(rest: str, spec: str) -> None:
    if not rest:
        raise PolicySpecError(f"policy spec {spec!r} needs a checkpoint: '{spec.partition(':')[0]}:PATH_OR_ID'")


def _sb3_factory(scheme: str) -> Factory:
    def make(rest: str, spec: str, **kwargs) -> BehaviourPolicy:
        from ldt.policies.sb3_policy import SB3Policy

        return SB3Policy.load(scheme, rest, **kwargs)

    return make


def _is_checkpoint_ref(spec: str) -> bool:
    """A folder that exists, or something shaped like a Hub id (namespace/name[@rev])."""
    if Path(spec).exists():
        return True
    name = spec.split("@", 1)[0]
    return ":" not in spec and name.count("/") == 1 and all(name.split("/"))


def make_checkpoint_policy(spec: str, **kwargs) -> BehaviourPolicy:
    """A checkpoint folder or Hub id, built by the model type its config.json records (see ldt.models.registry)."""
    from ldt.policies.latent_policy import load_latent_policy

    return load_latent_policy(spec, **kwargs)


register_scheme("random", _validate_random, _make_random)
register_scheme("pursuit", _validate_pursuit, _make_pursuit)
register_scheme("ppo", _validate_sb3, _sb3_factory("ppo"))
register_scheme("ppo-lstm", _validate_sb3, _sb3_factory("ppo-lstm"))


def _make_lerobot(rest: str, spec: str, **kwargs) -> BehaviourPolicy:
    from ldt.policies.lerobot_policy import load_lerobot_policy

    return load_lerobot_policy(rest, **kwargs)


register_scheme("lerobot", _validate_sb3, _make_lerobot)  # same check: `lerobot:` needs a checkpoint


def _lookup(spec: str) -> tuple[str, tuple[Validate, Factory] | None]:
    """(the text after `SCHEME:`, the scheme's entry), or (spec, None) for a checkpoint reference."""
    scheme, _, rest = spec.partition(":")
    entry = SCHEMES.get(scheme)
    if entry is not None:
        return rest, entry
    if _is_checkpoint_ref(spec):
        return spec, None
    if spec.startswith((".", "/", "~")) or spec.count("/") > 1:  # meant as a folder, not a spec
        raise PolicySpecError(f"{spec}: no such folder (a dt/bc checkpoint folder was expected)")
    raise PolicySpecError(f"unknown policy spec {spec!r}; {SPEC_HELP}")


def validate_spec(spec: str) -> None:
    """Cheap syntax check before any work starts (files are checked when the policy loads)."""
    rest, entry = _lookup(spec)
    if entry is not None:
        entry[0](rest, spec)


def make_policy(spec: str, **kwargs) -> BehaviourPolicy:
    """Build a behaviour policy from its spec string; an unknown spec lists the valid ones."""
    rest, entry = _lookup(spec)
    if entry is None:
        return make_checkpoint_policy(spec, **kwargs)
    entry[0](rest, spec)
    return entry[1](rest, spec, **kwargs)


__all__ = ["BehaviourPolicy", "clip_action", "make_policy", "validate_spec", "register_scheme", "SCHEMES",
           "PolicySpecError", "SPEC_HELP"]
