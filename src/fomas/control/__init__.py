"""Controllers: reference estimator, control laws (plain, sliding mode, saturated,
classical protocol) and event triggers, each a part with its own kernels."""

from fomas.control.estimator import IdealReference, Reference, ReferenceEstimator
from fomas.control.laws import Law, PlainLaw, SaturatedLinearLaw
from fomas.control.protocol import LinearProtocol
from fomas.control.sliding_mode import SlidingModeLaw
from fomas.control.triggers import Eq4Trigger, Periodic, Theorem3Trigger, Trigger, lemma5_bound

__all__ = [
    "Eq4Trigger",
    "IdealReference",
    "Law",
    "LinearProtocol",
    "Periodic",
    "PlainLaw",
    "Reference",
    "ReferenceEstimator",
    "SaturatedLinearLaw",
    "SlidingModeLaw",
    "Theorem3Trigger",
    "Trigger",
    "lemma5_bound",
]
