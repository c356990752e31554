"""Caputo fractional systems: steppers, memory (history) strategies, noise and delay.

The public entry points are :func:`solve` (a whole run) and :class:`Stepper` (one step
at a time, for closed loops), the delay buffer :class:`DelayBuffer`, and the exact
references :func:`mittag_leffler` and :func:`linear_solution`.
"""

from fomas.fractional.delay import ConstantDelay, DelayBuffer, VaryingDelay
from fomas.fractional.mittag_leffler import linear_solution, mittag_leffler
from fomas.fractional.noise import BrownianIncrements, spawn_generators
from fomas.fractional.soe import SOEKernel, gl_soe, power_law_soe
from fomas.fractional.stepper import GL, METHODS, PECE, Rect, Solution, Stepper, Trap, solve

__all__ = [
    "GL",
    "METHODS",
    "PECE",
    "BrownianIncrements",
    "ConstantDelay",
    "DelayBuffer",
    "Rect",
    "SOEKernel",
    "Solution",
    "Stepper",
    "Trap",
    "VaryingDelay",
    "gl_soe",
    "linear_solution",
    "mittag_leffler",
    "power_law_soe",
    "solve",
    "spawn_generators",
]
