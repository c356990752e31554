"""Controllers: reference estimator, control laws (plain, sliding mode, saturated,
classical protocol) and event triggers."""

from fomas.control.estimator import IdealReference, ReferenceEstimator
from fomas.control.laws import LinearProtocol, PlainLaw, SaturatedLinearLaw, SlidingModeLaw
from fomas.control.triggers import Eq4Trigger, Periodic, Theorem3Trigger, Trigger, lemma5_bound

__all__ = [
    "Eq4Trigger",
    "IdealReference",
    "LinearProtocol",
    "Periodic",
    "PlainLaw",
    "ReferenceEstimator",
    "SaturatedLinearLaw",
    "SlidingModeLaw",
    "Theorem3Trigger",
    "Trigger",
    "lemma5_bound",
]
