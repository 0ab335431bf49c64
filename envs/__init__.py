"""The paper's six STL-specified MuJoCo benchmarks.

- :mod:`envs.specs`: the specs (the paper's Table 3) and each env's named signals;
- :func:`envs.make` / :func:`envs.register` (:mod:`envs.brax_envs`): the Brax form,
  functional and jit-able, single or batched and auto-resetting;
- :mod:`envs.gym`: gymnasium wrappers (single and vector envs) with the same reward for
  C-MuJoCo users.
"""

from envs.brax_envs import (BACKENDS, BatchedSTLEnv, EnvDefinition, STLEnv, default_formula,
                            import_env, spec_texts, make, register, signal_names)
from envs.gym_ids import GYM_IDS, register_gym_ids
from envs.specs import (ENV_SPECS, SPEC_FORMS, EnvSpec, canonical_name, get_spec,
                        normalised_for_agm)

register_gym_ids()   # gymnasium.make("jaxstl/Hopper-v5", semantics="sss") after `import envs`

__all__ = ["ENV_SPECS", "EnvSpec", "get_spec", "canonical_name", "normalised_for_agm", "make",
           "register", "STLEnv", "BatchedSTLEnv", "BACKENDS", "default_formula", "SPEC_FORMS",
           "signal_names", "EnvDefinition", "import_env", "spec_texts", "GYM_IDS"]
