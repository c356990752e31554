"""The time-stepping methods, one file each (see :mod:`fomas.fractional.methods.base`).

``"pece"`` (:class:`PECE`), ``"rect"`` (:class:`Rect`), ``"gl"`` (:class:`GL`) and the
implicit ``"trap"`` (:class:`Trap`).
"""

from fomas.fractional.methods.base import Method
from fomas.fractional.methods.gl import GL
from fomas.fractional.methods.pece import PECE
from fomas.fractional.methods.rect import Rect
from fomas.fractional.methods.trap import Trap

__all__ = ["GL", "METHODS", "PECE", "Method", "Rect", "Trap"]

#: The methods by name (a new method: its file, and a line here).
METHODS: dict[str, type[Method]] = {"pece": PECE, "rect": Rect, "gl": GL, "trap": Trap}
