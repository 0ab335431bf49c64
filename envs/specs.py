"""The paper's six benchmarks: their STL specs (Table 3) and their named signals.

Signals are read from MuJoCo's generalised coordinates, so one table serves the
gymnasium (C MuJoCo) form and the Brax/MJX form alike: each ``signals`` function takes
``qpos``, ``qvel``, the action and, for Humanoid, the centre of mass and its velocity,
and uses only indexing and arithmetic (it works on NumPy and JAX arrays).

Specs are liveness ``and`` safety, a top-level conjunction (docs/semantics.md §2); the
form the paper's code trained on is ``EnvSpec.formula_as("as-coded")``. Where the paper's
typeset table and its code differ (docs/paper.md), we use the typeset bounds (Walker2d
``0.8 < z < 2``, Ant ``0.2 < z < 1``, Humanoid ``vx > 0.5`` and ``1 < z < 2``); gym's
healthy ranges stay the termination rule.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Mapping, Optional, Sequence

import jaxstl
from jaxstl import parse
from jaxstl.online import OnlineFormula
from jaxstl import syntax as S
from jaxstl.semantics import AGM

__all__ = ["EnvSpec", "ENV_SPECS", "get_spec", "normalised_for_agm", "SPEC_FORMS", "ANT_MODELS",
           "ResolvedSpec", "resolve_spec", "always_part"]

SPEC_FORMS = ("as-written", "as-coded")
"""How a two-part spec is read: as written, ``eventually[0,a](live) and always[0,b](safe)``
(a top-level conjunction, our grammar's reading); or as the paper's code trained on it:
RTAMT's grammar binds ``and`` tighter than ``eventually``, so its monitors computed
``eventually[0,a]((live) and always[0,b](safe))`` (docs/paper.md)."""
ANT_MODELS = ("brax", "gym-start")
"""Ant's model: ``brax``, Brax's ``ant.xml`` as it is (the torso starts at 0.55 m with the
ankles bent to +-1 rad, and only the four foot spheres touch the floor, so a collapsing Ant
sinks through it); ``gym-start``, the same file with gymnasium Ant-v5's start and floor:
the torso at 0.75 m with every joint at 0, and every geom touching the floor (gymnasium's
``ant.xml`` leaves ``contype`` at MuJoCo's default of 1). docs/benchmarks.md, "Where an
episode starts", measures both beside Ant-v5."""


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    """One benchmark: its names, spec, signal table and AGM scales."""

    name: str
    gym_id: str
    brax_name: str
    liveness: str
    safety: Optional[str]
    signal_doc: Mapping[str, str]   # name -> meaning (the env's full signal table)
    signals: Callable               # (qpos, qvel, action, com, com_vel, height) -> {name: value}
    agm_scales: Mapping[str, float]  # per signal: predicate margins are divided by this
    needs_com: bool = False
    gym_action_high: float = 1.0    # gymnasium's action bound (Humanoid-v5: 0.4); the
                                    # policy acts in [-1, 1] and the env scales (docs/paper.md)
    health_is_safety: bool = False  # gym's (and Brax's) unhealthy termination fires exactly
                                    # when the safety part's state formula is violated
                                    # (Walker2d, Ant, Humanoid); Hopper's check is tighter
                                    # (|angle| < 0.2 rad against the spec's 1 rad)

    @property
    def action_size(self) -> int:
        """The MuJoCo model's actuators: the action size of the gymnasium and the Brax form
        alike (tests/test_specs.py checks it against gymnasium's)."""
        return _ACTION_SIZES[self.name]

    @property
    def spec(self) -> str:
        return self.liveness if self.safety is None else f"{self.liveness} and {self.safety}"

    @property
    def formula(self) -> S.Formula:
        return parse(self.spec)

    def formula_as(self, form: str = "as-written") -> S.Formula:
        """The spec in one of :data:`SPEC_FORMS`."""
        if form not in SPEC_FORMS:
            raise ValueError(f"unknown spec form {form!r}; choose one of {', '.join(SPEC_FORMS)}")
        if form == "as-written" or self.safety is None:
            return self.formula
        live = parse(self.liveness)
        return S.Eventually(S.And((live.child, parse(self.safety))), live.a, live.b)


_ACTION_SIZES = {"halfcheetah": 6, "hopper": 3, "ant": 8, "walker2d": 6, "swimmer": 2,
                 "humanoid": 17}


def _rms(action):
    """Action magnitude: sqrt(mean_i u_i^2), the paper's CC_t (one action vector: an
    array, or a list of Python floats as the gymnasium wrapper passes it)."""
    if isinstance(action, list):
        return math.sqrt(sum([u * u for u in action]) / len(action))
    return ((action @ action) / action.shape[-1]) ** 0.5


def _planar(joints):
    """Hopper / Walker2d / HalfCheetah: qpos = [rootx, rootz, rooty, *joints].

    ``z`` is the torso's height above the floor, ``height``, read from the simulator's
    body positions, not ``qpos[1]``: the rootz joint's value is the absolute height in
    gym's Hopper and Walker2d models (their joint has ``ref=1.25``) but the displacement
    from the initial height in Brax's (no ``ref``: it starts at 0), so ``z > 0.7`` could
    never hold on the Brax forms (tests/test_envs_brax.py compares the two forms)."""

    def signals(qpos, qvel, action, com=None, com_vel=None, height=None):
        z = qpos[1] if height is None else height
        out = {"x": qpos[0], "z": z, "a": qpos[2], "v": qvel[0], "vx": qvel[0],
               "vz": qvel[1], "omega": qvel[2], "u": _rms(action)}
        out.update({name: qpos[3 + i] for i, name in enumerate(joints)})
        return out

    return signals


_PLANAR_DOC = {"x": "torso x position (m)", "z": "torso height above the floor (m)",
               "a": "torso pitch angle (rad)", "v": "torso forward velocity (m/s)",
               "vx": "same as v", "vz": "torso vertical velocity (m/s)",
               "omega": "torso pitch rate (rad/s)", "u": "action magnitude sqrt(mean u_i^2)"}


def _ant(qpos, qvel, action, com=None, com_vel=None, height=None):
    out = {"x": qpos[0], "y": qpos[1], "z": qpos[2], "vx": qvel[0], "vy": qvel[1],
           "vz": qvel[2], "dist": (qpos[0] * qpos[0] + qpos[1] * qpos[1]) ** 0.5,
           "u": _rms(action)}
    for leg in range(4):
        out[f"hip_{leg + 1}"] = qpos[7 + 2 * leg]
        out[f"ankle_{leg + 1}"] = qpos[8 + 2 * leg]
    return out


def _swimmer(qpos, qvel, action, com=None, com_vel=None, height=None):
    return {"x": qpos[0], "y": qpos[1], "vx": qvel[0], "vy": qvel[1], "a1": qpos[2],
            "a2": qpos[3], "a3": qpos[4], "u": _rms(action)}


def _humanoid(qpos, qvel, action, com=None, com_vel=None, height=None):
    return {"x": com[0], "vx": com_vel[0], "y": com[1], "vy": com_vel[1], "z": qpos[2],
            "torso_x": qpos[0], "torso_vx": qvel[0], "u": _rms(action)}


ENV_SPECS: dict[str, EnvSpec] = {s.name: s for s in [
    EnvSpec("halfcheetah", "HalfCheetah-v5", "halfcheetah",
            "eventually[0,10](v > 0.1)", None,
            {**_PLANAR_DOC, **{j: f"{j} joint angle (rad)" for j in
                               ("bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot")}},
            _planar(("bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot")),
            {"v": 5.0, "vx": 5.0}),
    EnvSpec("hopper", "Hopper-v5", "hopper",
            "eventually[0,15](v > 0.5)", "always[0,20]((z > 0.7) and (abs(a) < 1))",
            {**_PLANAR_DOC, **{j: f"{j} joint angle (rad)" for j in ("thigh", "leg", "foot")}},
            _planar(("thigh", "leg", "foot")),
            {"v": 2.0, "vx": 2.0, "z": 1.0, "a": 1.0}),
    EnvSpec("ant", "Ant-v5", "ant",
            "eventually[0,5](vx > 0.2)", "always[0,10]((z < 1) and (z > 0.2))",
            {"x": "torso x (m)", "y": "torso y (m)", "z": "torso height (m)",
             "vx": "torso x velocity (m/s)", "vy": "torso y velocity (m/s)",
             "vz": "torso vertical velocity (m/s)", "dist": "xy distance from the origin (m)",
             "u": "action magnitude sqrt(mean u_i^2)",
             **{f"{j}_{k}": f"{j} {k} angle (rad)" for j in ("hip", "ankle") for k in range(1, 5)}},
            _ant, {"vx": 2.0, "z": 1.0}, health_is_safety=True),
    EnvSpec("walker2d", "Walker2d-v5", "walker2d",
            "eventually[0,15](vx > 0.5)", "always[0,20]((z > 0.8) and (z < 2) and (abs(a) < 1))",
            {**_PLANAR_DOC, **{j: f"{j} joint angle (rad)" for j in
                               ("thigh", "leg", "foot", "thigh_left", "leg_left", "foot_left")}},
            _planar(("thigh", "leg", "foot", "thigh_left", "leg_left", "foot_left")),
            {"v": 2.0, "vx": 2.0, "z": 1.0, "a": 1.0}, health_is_safety=True),
    EnvSpec("swimmer", "Swimmer-v5", "swimmer",
            "eventually[0,15](vx > 0.1)",
            "always[0,20]((abs(a1) < 1) and (abs(a2) < 1) and (abs(a3) < 1))",
            {"x": "tip x (m)", "y": "tip y (m)", "vx": "tip x velocity (m/s)",
             "vy": "tip y velocity (m/s)", "a1": "first tip angle (rad)",
             "a2": "first rotor angle (rad)", "a3": "second rotor angle (rad)",
             "u": "action magnitude sqrt(mean u_i^2)"},
            _swimmer, {"vx": 0.5, "a1": 1.0, "a2": 1.0, "a3": 1.0}),
    EnvSpec("humanoid", "Humanoid-v5", "humanoid",
            "eventually[0,5](vx > 0.5)", "always[0,5]((z > 1) and (z < 2))",
            {"x": "centre-of-mass x (m)", "vx": "centre-of-mass x velocity (m/s)",
             "y": "centre-of-mass y (m)", "vy": "centre-of-mass y velocity (m/s)",
             "z": "torso height (m)", "torso_x": "torso x (m)",
             "torso_vx": "torso x velocity (m/s)", "u": "action magnitude sqrt(mean u_i^2)"},
            _humanoid, {"vx": 2.0, "z": 1.0}, needs_com=True, gym_action_high=0.4,
            health_is_safety=True),
]}


def _folded(name: str) -> str:
    return name.lower().replace("-", "").replace("_", "")


def get_spec(name: str) -> EnvSpec:
    """The benchmark that ``name`` spells in any case, as its gymnasium id or not
    (``ant``, ``Ant``, ``Ant-v5``); ValueError naming the six for any other name."""
    key = _folded(name)
    aliases = {_folded(s.gym_id): s.name for s in ENV_SPECS.values()}
    key = aliases.get(key, key)
    if key not in ENV_SPECS:
        raise ValueError(f"unknown env {name!r}; choose one of {', '.join(ENV_SPECS)}")
    return ENV_SPECS[key]


def canonical_name(name: str) -> str:
    """The benchmark's own name (a key of ``ENV_SPECS``) for any spelling of it that
    :func:`get_spec` accepts; any other name (a registered or ``module:function`` env)
    unchanged. Everything keyed by env name (presets, metrics, the paper's table) reads
    this one."""
    try:
        return get_spec(name).name
    except ValueError:
        return name


def normalised_for_agm(phi: S.Formula, scales: Mapping[str, float]) -> S.Formula:
    """``phi`` with every predicate's margin divided by a scale, so that robustness lies
    roughly in [-1, 1] as AGM needs: ``lhs > rhs`` becomes ``(lhs - rhs) / s > 0``, with
    ``s`` the largest scale of the signals the predicate reads (1 when none is given).
    Signs, and so Boolean satisfaction, are unchanged."""

    def scaled(node):
        if not isinstance(node, S.Predicate):
            return node
        names = sorted(set(node.lhs.signals) | set(node.rhs.signals))
        scale = max((scales.get(n, 1.0) for n in names), default=1.0)
        if not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"AGM scale for {names} must be positive, got {scale}")
        margin = S.BinOp("-", node.lhs, node.rhs)
        return S.Predicate(S.BinOp("/", margin, S.Const(scale)), node.op, S.Const(0.0))

    return S.transform(phi, scaled)


@dataclasses.dataclass(frozen=True)
class ResolvedSpec:
    """What an env's reward and SAT metric are computed from, checked."""

    formula: S.Formula             # the reward formula (normalised for AGM when defaulted)
    safety: Optional[S.Formula]    # the formula behind the SAT metric, or None
    semantics: "jaxstl.Semantics"

    @property
    def signals(self) -> tuple[str, ...]:
        """Every signal the two formulas read, sorted."""
        return tuple(sorted(set(self.formula.signals)
                            | set(self.safety.signals if self.safety is not None else ())))


def always_part(formula: S.Formula) -> Optional[S.Formula]:
    """The safety part of a spec: the spec itself if it is an ``always``, else the
    conjunction of its top-level ``always`` children (None when there is none), e.g.
    ``always[0,20]((z > 0.9) and (v < 1.5))`` of ``eventually[0,10](v > 0.5) and
    always[0,20]((z > 0.9) and (v < 1.5))``: what SAT scores when a spec comes without an
    explicit safety formula."""
    if isinstance(formula, S.Always):
        return formula
    if isinstance(formula, S.And):
        parts = tuple(c for c in formula.children() if isinstance(c, S.Always))
        if parts:
            return parts[0] if len(parts) == 1 else S.And(parts)
    return None


def break_weighted_safety(formula: S.Formula, weight: float) -> S.Formula:
    """``formula`` with its safety part (:func:`always_part`'s: the formula itself if it is
    an ``always``, else its top-level ``always`` conjuncts) ``jaxstl.break_weighted`` by
    ``weight``: a break of it counts ``weight`` times its size in the reward, while room to
    spare pays as before and every sign, so what satisfies the spec, stays. ValueError,
    naming the formula, where there is no such part to weight."""
    S.check_break_weight(weight)
    if isinstance(formula, S.Always):
        return jaxstl.break_weighted(formula, weight)
    if isinstance(formula, S.And) and always_part(formula) is not None:
        return S.And(tuple(jaxstl.break_weighted(c, weight) if isinstance(c, S.Always) else c
                           for c in formula.children()))
    raise ValueError(f"a safety break weight needs a safety part in the reward, and the "
                     f"reward formula {formula} has no top-level always part: weight 1 "
                     "(the default), or a spec with one (a paper spec: its as-written "
                     "form, --spec-form as-written)")


def check_unsafe_termination(terminate_when_unsafe: bool, safety, spec) -> None:
    """``terminate_when_unsafe`` ends an episode when the safety part is violated: refused,
    naming the spec, when there is none to watch (the Brax and gymnasium forms alike)."""
    if terminate_when_unsafe and safety is None:
        raise ValueError(f"terminate_when_unsafe needs a safety part to watch, and the spec "
                         f"{spec} has no top-level always part: pass safety=... (--safety)")


def check_spec_margin(margin) -> None:
    """Refuse a spec margin (``resolve_spec``'s, ``--spec-margin``'s) that is not a finite
    number >= 0, naming it."""
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) \
            or not (math.isfinite(margin) and margin >= 0):
        raise ValueError(f"a spec margin must be a finite number >= 0, got {margin!r}")


def resolve_spec(env: str, semantics="sss", spec=None, safety=None,
                 spec_form: str = "as-written", *, bench: Optional[EnvSpec] = None,
                 default_spec=None, default_safety=None,
                 signal_names: Optional[Sequence[str]] = None,
                 margin: float = 0.0, safety_break_weight: float = 1.0) -> ResolvedSpec:
    """The one place where an env's reward spec is decided and checked (``envs.make``,
    ``envs.gym.STLReward``, ``envs.gym.make_vec`` and the evaluation all come here).

    ``spec=None`` takes the default: the benchmark's spec (``bench``) in ``spec_form``,
    normalised for AGM, or a registered env's ``default_spec``; its safety part comes
    along unless ``safety`` is given. Checks, each error naming the culprit: the spec
    form, that both formulas read only ``signal_names`` (when given), and that both are
    finite right after a reset (a ``+inf`` reward would be a useless reward, a ``+inf``
    safety value would count as satisfied).

    ``margin`` (a training env's, ``SACConfig.spec_margin``): both formulas
    ``jaxstl.tightened`` by it, in the signals' units and before AGM's normalisation, so
    that the reward, and a termination on the safety part, ask for the spec with that much
    to spare; a scored env keeps 0, the spec as written. ``safety_break_weight`` (a
    training env's, ``SACConfig.safety_break_weight``): the reward formula's safety part
    :func:`break_weighted_safety`, after any margin; the safety formula itself, which SAT
    and a termination read by its sign alone, is left as it is. A scored env keeps 1."""
    sem = jaxstl.semantics(semantics)
    agm_scales = None         # a default spec under AGM: normalised, once any margin is on
    if spec_form not in SPEC_FORMS:
        raise ValueError(f"unknown spec form {spec_form!r}; choose one of {', '.join(SPEC_FORMS)}")
    if spec is None:
        if bench is not None:
            formula = bench.formula_as(spec_form)
            if isinstance(sem, AGM):     # the paper's code's AGM too (after any margin)
                agm_scales = bench.agm_scales
            default_safety = bench.safety
        elif default_spec is not None:
            formula = parse(default_spec)
            default_safety = default_safety or always_part(formula)
        else:
            raise ValueError(f"{env} is not one of the six benchmarks: pass spec=")
        if safety is None:
            safety = default_safety
    else:
        formula = parse(spec)
        if safety is None:
            safety = always_part(formula)
    safety = None if safety is None else parse(safety)
    if margin:
        check_spec_margin(margin)
        formula = jaxstl.tightened(formula, margin)
        safety = None if safety is None else jaxstl.tightened(safety, margin)
    if safety_break_weight != 1:
        formula = break_weighted_safety(formula, safety_break_weight)
    if agm_scales is not None:
        formula = normalised_for_agm(formula, agm_scales)
    if signal_names is not None:
        for what, phi in (("spec", formula), ("safety", safety)):
            missing = [] if phi is None else [n for n in phi.signals if n not in signal_names]
            if missing:
                raise KeyError(f"the {what} reads {missing[0]!r}, which {env} does not have; "
                               f"its signals are: {', '.join(signal_names)}")
    for what, phi in (("reward", formula), ("safety", safety)):
        if phi is not None and not OnlineFormula(phi).finite_from_start:
            raise ValueError(f"the {what} formula {phi} can be infinite right after a reset "
                             "(a window with a > 0, or a bare true/false); start every "
                             "window at 0")
    return ResolvedSpec(formula, safety, sem)
