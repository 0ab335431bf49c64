"""The trainers (CrossQ and SAC on the STL reward), evaluation and the ``jaxstl`` command
line. ``agents.load_controller`` turns a trained run into a jitted ``act(obs)``
(:mod:`agents.controller`); it is imported on first use, so that ``import agents`` and the
engine-only commands need no RL stack."""

__all__ = ["load_controller"]


def __getattr__(name):
    if name == "load_controller":
        from agents.controller import load_controller

        return load_controller
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
