"""workcell.pinhole: one place for a camera's intrinsics — image size, focal lengths and principal
point in pixels — as a scene declares them and every image message carries them. The projection
that uses them is workcell.perception.camera's (docs/perception.md)."""
import math
from dataclasses import dataclass


class FrameError(ValueError):
    """An image message that cannot be used (encoding, size, intrinsics); the text says why."""


@dataclass(frozen=True)
class Intrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_message(cls, msg):
        """The pinhole of an image_t or depth_image_t; FrameError when it is not usable."""
        k = cls(int(msg.width), int(msg.height), float(msg.fx), float(msg.fy),
                float(msg.cx), float(msg.cy))
        k.check()
        return k

    def check(self):
        if self.width <= 0 or self.height <= 0:
            raise FrameError("image size %dx%d is not positive" % (self.width, self.height))
        for name in ("fx", "fy", "cx", "cy"):
            if not math.isfinite(getattr(self, name)):
                raise FrameError("%s is not finite" % name)
        if self.fx <= 0 or self.fy <= 0:
            raise FrameError("the focal lengths fx=%g, fy=%g are unknown or not positive"
                             % (self.fx, self.fy))

    def matches(self, other, tolerance_px=1e-6):
        return (self.width, self.height) == (other.width, other.height) and all(
            abs(getattr(self, n) - getattr(other, n)) <= tolerance_px
            for n in ("fx", "fy", "cx", "cy"))
