"""Your own env from the command line: Brax's inverted pendulum (MJX) with a spec of our
own, trained by

    jaxstl train --env examples.custom_env:pendulum --steps 50000

(from the repository's root, so that ``examples`` is importable; any installed or
importable module works the same way). ``pendulum()`` returns an ``envs.EnvDefinition``:
how to build the Brax env, which named signals a spec may read, and the default spec. A
``--spec`` on the command line replaces the default one; ``jaxstl evaluate`` and ``jaxstl
plot`` read the run like any other.
"""

import envs

# keep the pole within 0.2 rad of upright, and bring the cart back near the middle
SPEC = "eventually[0,20](abs(x) < 0.5) and always[0,10](abs(theta) < 0.2)"


def _signals(previous, state, action):
    """The pendulum's generalised coordinates as named signals (``state`` is MJX data)."""
    return {"x": state.q[0], "theta": state.q[1], "v": state.qd[0], "omega": state.qd[1],
            "u": abs(action[0])}


def _build(**options):
    from brax import envs as brax_envs

    return brax_envs.get_environment("inverted_pendulum", backend="mjx", **options)


def pendulum() -> envs.EnvDefinition:
    return envs.EnvDefinition(factory=_build, spec=SPEC, signals=_signals,
                              signal_names=("x", "theta", "v", "omega", "u"))
