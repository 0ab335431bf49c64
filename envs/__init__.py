"""The paper's six STL-specified MuJoCo benchmarks.

Done so far: the spec and signal tables (:mod:`envs.specs`) and the gymnasium wrapper
(:mod:`envs.gym`). The batched Brax/MJX form (``envs.make``) is still to come.
"""

from envs.specs import ENV_SPECS, EnvSpec, get_spec, normalised_for_agm

__all__ = ["ENV_SPECS", "EnvSpec", "get_spec", "normalised_for_agm"]
