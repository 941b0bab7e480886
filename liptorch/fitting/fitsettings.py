"""Settings of speaker adaptation (:func:`liptorch.fitting.fit.fit_speaker`)."""
from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import ConfigError
from ..settings import check_choice, check_float, check_int
from .targets import TargetSettings

OPTIMIZERS = ("autograd", "nelder-mead")
JACOBIANS = ("analytic", "autograd")
PRIORS = ("fixed", "learned")
ANCHORS = ("mean", "start")
SHIFTS = ("hold", "shrunk")


@dataclass
class FitSettings:
    optimizer: str = "autograd"
    w_curve: float = 0.0
    # The defaults fit the visible side (C1–C3, M) to the scan with the smoothness across sections
    # alone and leave the hidden half (C5–C7) at the start, as the seed's per-section fit does;
    # measured with experiments/fit_vs_nelder_mead.py (docs/fit-accuracy.md): w_learned 0.002 put the
    # visible lip up to 0.006 mm further from the truth than Nelder–Mead on held-out ICT faces, and any
    # move of the hidden half (w_smooth_hidden, w_conditional, hidden_shift "shrunk") put the inside up
    # to 0.035–0.048 mm further from it on some of them (nearer on average).  The old defaults:
    # w_smooth_hidden 0.002, w_learned 0.002, w_conditional 0.0001.
    w_smooth: float = 0.002  # neighbouring sections alike: the visible side (C1–C3, M) ...
    w_smooth_hidden: float = 0.0  # ... and the hidden half (C5–C7)
    w_prior: float = 0.0002
    # "fixed": the isotropic pull w_prior Σ|D(p − p⁰)|² toward the thickness-corrected defaults;
    # "learned": the visible control points' marginal Mahalanobis pull (w_learned) and the hidden
    # half's conditional Gaussian given them (w_conditional), liptorch/data/lip_prior_v2.npz: the
    # hidden control points follow the visible ones only as far as their learned correlation says
    prior: str = "learned"
    w_learned: float = 0.0
    w_conditional: float = 0.0
    # where the hidden half's conditional is anchored: "mean", μ_h + B (v − μ_v); "start", h⁰ + B (v − v⁰)
    hidden_anchor: str = "mean"
    # "hold": the hidden half as the fit leaves it; "shrunk": then moved by the learned conditional's
    # shift B (v − v⁰) given the fitted visible side, scaled by max(0, 1 − shift_threshold / m²), m² its
    # Mahalanobis size (solvers.shrunk_hidden_shift; prior "learned" only; it replaces the fitted hidden half)
    hidden_shift: str = "hold"
    shift_threshold: float = 10.0
    # hold the hidden half: w_hidden Σ_s mean_m |D_s N(t⁰_m) (c − c⁰)|², the start curve's hidden
    # samples (t⁰_m beyond its extreme point) kept in place unless the visible evidence pays for moving them
    w_hidden: float = 0.0
    lm_iters: int = 20
    lbfgs_iters: int = 30
    jacobian: str = "analytic"  # the Levenberg–Marquardt Jacobian: closed form, or autograd (the reference)
    targets: TargetSettings = field(default_factory=TargetSettings)

    def __post_init__(self):
        self.optimizer = check_choice("optimizer", self.optimizer, OPTIMIZERS)
        self.jacobian = check_choice("jacobian", self.jacobian, JACOBIANS)
        self.prior = check_choice("prior", self.prior, PRIORS)
        self.hidden_anchor = check_choice("hidden_anchor", self.hidden_anchor, ANCHORS)
        self.hidden_shift = check_choice("hidden_shift", self.hidden_shift, SHIFTS)
        for k in ("w_curve", "w_smooth", "w_smooth_hidden", "w_prior", "w_learned", "w_conditional", "w_hidden", "shift_threshold"):  # relative to the data term (weight 1)
            setattr(self, k, check_float(k, getattr(self, k), 0.0, 1000.0))
        self.lm_iters = check_int("lm_iters", self.lm_iters, 0, 10000)  # 0: the linear start only
        self.lbfgs_iters = check_int("lbfgs_iters", self.lbfgs_iters, 0, 10000)
        if not isinstance(self.targets, TargetSettings):
            raise ConfigError(f"targets: expected a TargetSettings, got {type(self.targets).__name__}")
