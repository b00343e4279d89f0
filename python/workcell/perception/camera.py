"""workcell.perception.camera: the pinhole model of a depth camera, its pose, and its LCM images.

Conventions are sim_bridge's (sim_bridge/src/camera.hpp), which are also a Kinect driver's:

* the optical frame is x right, y down, z forward; pixel (col, row) is centred at image
  coordinates (u, v) = (col, row), so a point p of the optical frame projects to
  u = fx p.x / p.z + cx, v = fy p.y / p.z + cy;
* depth is z in the optical frame (not the range along the ray), in millimetres, 0 = no reading;
* RGB and depth come from the same pinhole (registered), so one model serves both images.

Intrinsics travel in every image message (fx, fy, cx, cy). The extrinsics, the camera's optical
frame in base_link, come from the cell's FRAMES (workcell.frames; docs/perception.md).
"""
import numpy as np

from workcell.frames import look_at  # noqa: F401 (part of this module's API)
from workcell.pinhole import FrameError, Intrinsics  # noqa: F401 (part of this module's API)

# Decoding images needs OpenCV (jpeg, png); imported here so a missing wheel is one clear error.
try:
    import cv2
except ImportError:  # pragma: no cover - opencv-python-headless is in requirements.txt
    cv2 = None

RGB_ENCODINGS = ("rgb8", "bgr8", "rgba8", "mono8", "jpeg")
DEPTH_ENCODINGS = ("mono16", "png")
_BYTES_PER_PIXEL = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "mono8": 1}


# ---- the pinhole ---------------------------------------------------------------------------------

class CameraModel:
    """A pinhole camera at a pose: `pose` (4x4) is the optical frame in base_link."""

    def __init__(self, intrinsics, pose):
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
            raise ValueError("the camera pose must be a finite 4x4 matrix")
        self.k = intrinsics
        self.pose = pose
        self.rotation = pose[:3, :3]
        self.origin = pose[:3, 3].copy()

    def with_intrinsics(self, intrinsics):
        return CameraModel(intrinsics, self.pose)

    def ray_directions(self, u, v):
        """Directions in base_link of the rays through image points (u, v), scaled so that the
        optical z component is 1: origin + depth * direction is the point at that depth."""
        u = np.asarray(u, dtype=float)
        v = np.asarray(v, dtype=float)
        optical = np.stack([(u - self.k.cx) / self.k.fx, (v - self.k.cy) / self.k.fy,
                            np.ones_like(u)], axis=-1)
        return optical @ self.rotation.T

    def back_project(self, u, v, depth_m):
        """Points in base_link at optical depth `depth_m` (m) behind image points (u, v)."""
        return self.origin + np.asarray(depth_m, dtype=float)[..., None] * self.ray_directions(u, v)

    def project(self, points):
        """Image points (u, v) and optical depth z of base_link points (..., 3)."""
        optical = (np.asarray(points, dtype=float) - self.origin) @ self.rotation
        z = optical[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.k.fx * optical[..., 0] / z + self.k.cx
            v = self.k.fy * optical[..., 1] / z + self.k.cy
        return u, v, z


# ---- image messages ------------------------------------------------------------------------------

def _need_cv2(what):
    if cv2 is None:
        raise FrameError("decoding %s needs OpenCV (pip install opencv-python-headless)" % what)


def decode_rgb(msg):
    """An image_t as an (height, width, 3) uint8 RGB array; FrameError says why it cannot be."""
    if msg.width <= 0 or msg.height <= 0:
        raise FrameError("image size %dx%d is not positive" % (msg.width, msg.height))
    if msg.size != len(msg.data):
        raise FrameError("size %d does not match the %d data bytes" % (msg.size, len(msg.data)))
    if msg.encoding == "jpeg":
        _need_cv2("jpeg")
        bgr = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise FrameError("the jpeg data does not decode")
        if bgr.shape[:2] != (msg.height, msg.width):
            raise FrameError("the jpeg is %dx%d, the message says %dx%d"
                             % (bgr.shape[1], bgr.shape[0], msg.width, msg.height))
        return bgr[..., ::-1].copy()
    bpp = _BYTES_PER_PIXEL.get(msg.encoding)
    if bpp is None:
        raise FrameError("colour encoding %r is not one of %s" % (msg.encoding, ", ".join(RGB_ENCODINGS)))
    if msg.row_stride < bpp * msg.width or msg.row_stride * msg.height > msg.size:
        raise FrameError("%s with row_stride %d and %d bytes cannot hold %dx%d pixels"
                         % (msg.encoding, msg.row_stride, msg.size, msg.width, msg.height))
    rows = np.frombuffer(bytes(msg.data), np.uint8)[:msg.row_stride * msg.height]
    pixels = rows.reshape(msg.height, msg.row_stride)[:, :bpp * msg.width].reshape(
        msg.height, msg.width, bpp)
    if msg.encoding == "mono8":
        return np.repeat(pixels, 3, axis=2)
    if msg.encoding == "bgr8":
        return pixels[..., ::-1].copy()
    return pixels[..., :3].copy()


def decode_depth(msg):
    """A depth_image_t as (height, width) uint16 millimetres (0 = no reading); FrameError else."""
    if msg.width <= 0 or msg.height <= 0:
        raise FrameError("depth size %dx%d is not positive" % (msg.width, msg.height))
    if msg.size != len(msg.data):
        raise FrameError("size %d does not match the %d data bytes" % (msg.size, len(msg.data)))
    if msg.encoding == "png":
        _need_cv2("png")
        image = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_UNCHANGED)
        if image is None or image.dtype != np.uint16 or image.ndim != 2:
            raise FrameError("the png data is not a 16-bit greyscale image")
        if image.shape != (msg.height, msg.width):
            raise FrameError("the png is %dx%d, the message says %dx%d"
                             % (image.shape[1], image.shape[0], msg.width, msg.height))
        return image
    if msg.encoding != "mono16":
        raise FrameError("depth encoding %r is not one of %s" % (msg.encoding, ", ".join(DEPTH_ENCODINGS)))
    if msg.row_stride < 2 * msg.width or msg.row_stride * msg.height > msg.size:
        raise FrameError("mono16 with row_stride %d and %d bytes cannot hold %dx%d pixels"
                         % (msg.row_stride, msg.size, msg.width, msg.height))
    rows = np.frombuffer(bytes(msg.data), np.uint8)[:msg.row_stride * msg.height]
    raw = rows.reshape(msg.height, msg.row_stride)[:, :2 * msg.width]
    return raw.copy().view("<u2").reshape(msg.height, msg.width).astype(np.uint16)
