"""workcell.perception.obstacles: coloured obstacles from one RGB-D frame (thesis 7.4, Fig. 7.7).

One place for turning a Kinect frame into obstacles: `ObstacleDetector(camera, config).detect(rgb,
depth_mm)` finds the pink and the black obstacles and fits each with an upright box or cylinder in
base_link — HSV segmentation, back-projection without mixed pixels, the top face's height, the
shape fitted to the sides and the silhouette, a `partial` mark when part is hidden, a reason when
nothing is found. Transport-free (arrays in, `Detection`s out); `workcell.perception.node` wires
it to LCM. The method step by step and the figures on the shipped scene: docs/perception.md.
"""
import math
from dataclasses import dataclass, field

import numpy as np

try:
    import cv2
except ImportError:  # pragma: no cover - opencv-python-headless is in requirements.txt
    cv2 = None

SHAPES = ("auto", "box", "cylinder")
# More than this share of a blob's columns hidden at the top: its height is only a lower bound.
TOP_HIDDEN_FRACTION = 0.2


@dataclass(frozen=True)
class ColourClass:
    """A colour to segment: OpenCV HSV bands (hue 0-179, wrapping when lo > hi; S, V 0-255)."""
    name: str
    hue: tuple = (0, 179)
    saturation: tuple = (0, 255)
    value: tuple = (0, 255)
    shape: str = "auto"

    def mask(self, hsv):
        """uint8 mask (255 = in the class) of an OpenCV HSV image."""
        lo, hi = self.hue
        hue_bands = [(lo, hi)] if lo <= hi else [(lo, 179), (0, hi)]
        mask = None
        for a, b in hue_bands:
            band = cv2.inRange(hsv, np.array([a, self.saturation[0], self.value[0]], np.uint8),
                               np.array([b, self.saturation[1], self.value[1]], np.uint8))
            mask = band if mask is None else cv2.bitwise_or(mask, band)
        return mask


# The scene's pink (1.0, 0.41, 0.71) is hue 330 deg (165 in OpenCV), saturation 0.59 (150): the
# band keeps it at every shade and leaves out the yellow arm (hue 25), the table (saturation 46)
# and the grey floor and tool. Black (0.05, 0.05, 0.05) is value 4-13 when lit; everything else
# in the cell, and the background, is above 24.
PINK = ColourClass("pink", hue=(150, 179), saturation=(90, 255), value=(40, 255))
BLACK = ColourClass("black", value=(0, 20))


@dataclass(frozen=True)
class DetectorConfig:
    classes: tuple = (PINK, BLACK)
    inflation: float = 0.02        # m, added to every dimension of a published primitive
    min_pixels: int = 60           # colour pixels of a component
    min_valid_points: int = 80     # of them, with a depth reading that is not an outlier
    min_side_points: int = 30      # points on the sides, between top and support
    max_per_class: int = 1         # components per colour (the largest first)
    opening_px: int = 3            # size of the morphological opening (0: none)
    depth_jump: float = 0.03       # m, from the 5x5 median depth: an outlier
    support_height: float = 0.0    # m, z of the table top in base_link
    extend_to_support: bool = True  # obstacles stand on the support: bottom = support_height
    side_margin: float = 0.02      # m, sides start this far below the top and above the bottom
    occlusion_margin: float = 0.05  # m, a neighbour this much closer hides the silhouette

    def check(self):
        for name in ("inflation", "depth_jump", "side_margin", "occlusion_margin"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError("%s must be a finite number >= 0, not %r" % (name, value))
        for name in ("min_pixels", "min_valid_points", "min_side_points", "max_per_class"):
            if int(getattr(self, name)) < 1:
                raise ValueError("%s must be at least 1" % name)
        for c in self.classes:
            if c.shape not in SHAPES:
                raise ValueError("class %s: shape %r is not one of %s" % (c.name, c.shape, SHAPES))
        return self


@dataclass
class Detection:
    """An upright primitive in base_link, as measured (no inflation)."""
    id: str
    colour: str
    shape: str                     # "box" or "cylinder"
    centre: np.ndarray             # (3,) m
    yaw: float = 0.0               # rad about z: the box's local x axis
    size: np.ndarray = None        # box: lengths along local x, y, z; cylinder: (2r, 2r, height)
    pixels: int = 0
    points: int = 0
    residual: float = 0.0          # m, RMS distance of the side points to the fitted outline
    partial: bool = False          # part of the outline was hidden (by the arm, the image border)

    @property
    def radius(self):
        return 0.5 * float(self.size[0])

    @property
    def height(self):
        return float(self.size[2])


@dataclass
class DetectionResult:
    detections: list = field(default_factory=list)
    rejected: list = field(default_factory=list)   # "pink: only 12 depth readings", ...


class ObstacleDetector:
    """Coloured upright obstacles from registered RGB + depth. See the module docstring."""

    def __init__(self, camera, config=None):
        if cv2 is None:
            raise RuntimeError("the obstacle detector needs OpenCV (opencv-python-headless)")
        self.camera = camera
        self.config = (config or DetectorConfig()).check()

    def detect(self, rgb, depth_mm):
        """Detections in a (h, w, 3) uint8 RGB image and its (h, w) uint16 depth (mm)."""
        k = self.camera.k
        if rgb.shape != (k.height, k.width, 3) or depth_mm.shape != (k.height, k.width):
            raise ValueError("images of %s and %s do not match the camera's %dx%d"
                             % (rgb.shape, depth_mm.shape, k.width, k.height))
        hsv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV)
        depth_m = depth_mm.astype(np.float64) * 1e-3
        result = DetectionResult()
        for colour in self.config.classes:
            for index, component in enumerate(self._components(colour.mask(hsv))):
                name = colour.name if index == 0 else "%s_%d" % (colour.name, index + 1)
                try:
                    result.detections.append(self._fit(name, colour, component, depth_m))
                except _Rejected as why:
                    result.rejected.append("%s: %s" % (name, why))
        return result

    # -- segmentation ------------------------------------------------------------------------

    def _components(self, mask):
        """Boolean masks of the largest components, biggest first (at most max_per_class)."""
        if self.config.opening_px > 1:
            kernel = np.ones((self.config.opening_px,) * 2, np.uint8)
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
        count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        areas = stats[1:, cv2.CC_STAT_AREA]
        order = [1 + i for i in np.argsort(-areas) if areas[i] >= self.config.min_pixels]
        for label in order[:self.config.max_per_class]:
            x, y, w, h = stats[label, :4]
            yield _Component(labels[y:y + h, x:x + w] == label, x, y)

    # -- fitting -----------------------------------------------------------------------------

    def _fit(self, name, colour, comp, depth_m):
        cfg = self.config
        rows, cols = np.nonzero(comp.mask)
        rows, cols = rows + comp.y0, cols + comp.x0
        depth = depth_m[rows, cols]
        keep = (depth > 0) & _consistent_depth(depth_m, comp, rows, cols, cfg.depth_jump)
        if keep.sum() < cfg.min_valid_points:
            raise _Rejected("only %d of %d pixels have a consistent depth reading (need %d)"
                            % (keep.sum(), len(rows), cfg.min_valid_points))
        points = self.camera.back_project(cols[keep], rows[keep], depth[keep])
        top = _top_height(points[:, 2], bandwidth=cfg.side_margin)
        bottom = cfg.support_height if cfg.extend_to_support else float(np.percentile(points[:, 2], 1))
        if top - bottom < 2 * cfg.side_margin:
            raise _Rejected("%.3f m high: too flat to tell its sides" % (top - bottom))
        sides = points[(points[:, 2] > bottom + cfg.side_margin) & (points[:, 2] < top - cfg.side_margin)]
        if len(sides) < cfg.min_side_points:
            raise _Rejected("only %d points on its sides (need %d)" % (len(sides), cfg.min_side_points))
        edges = self._silhouette_rays(comp, depth_m)
        fits = []
        if colour.shape in ("auto", "box"):
            fits.append(_fit_box(sides[:, :2], edges, self.camera.origin, (bottom, top), cfg))
        if colour.shape in ("auto", "cylinder"):
            fits.append(_fit_cylinder(sides[:, :2], edges, (bottom, top), cfg))
        fits = [f for f in fits if f is not None]
        if not fits:
            raise _Rejected("no primitive fits its %d side points" % len(sides))
        best = min(fits, key=lambda f: f.residual)
        centre = np.array([best.centre_xy[0], best.centre_xy[1], 0.5 * (top + bottom)])
        top_hidden = self._top_hidden_fraction(comp, depth_m) > TOP_HIDDEN_FRACTION
        return Detection(id=name, colour=colour.name, shape=best.shape, centre=centre,
                         yaw=best.yaw, size=np.array([*best.footprint, top - bottom]),
                         pixels=len(rows), points=int(keep.sum()), residual=best.residual,
                         partial=best.partial or top_hidden)

    def _top_hidden_fraction(self, comp, depth_m):
        """Share of the component's columns whose topmost pixel is an occlusion edge (something
        closer right above it, or the image's top border): the top seen is not the top."""
        columns = np.nonzero(comp.mask.any(axis=0))[0]
        top_rows = np.argmax(comp.mask[:, columns], axis=0) + comp.y0
        # _occluded walks along rows; on the transposed image it walks up the columns.
        hidden = _occluded(depth_m.T, columns + comp.x0, top_rows, -1, self.config.occlusion_margin)
        return float(hidden.mean()) if len(hidden) else 0.0

    def _silhouette_rays(self, comp, depth_m):
        """Per image row of the component: the rays through the outer edges of its first and last
        pixel (u -+ 0.5: on average the silhouette lies half a pixel beyond the last pixel centre),
        and whether something closer to the camera hides that end."""
        mask = comp.mask
        present = mask.any(axis=1)
        local_rows = np.nonzero(present)[0]
        first = np.argmax(mask[local_rows], axis=1)
        last = mask.shape[1] - 1 - np.argmax(mask[local_rows, ::-1], axis=1)
        rows = local_rows + comp.y0
        left_col, right_col = first + comp.x0, last + comp.x0
        rays = {}
        for side, col, step in (("left", left_col, -1), ("right", right_col, 1)):
            directions = self.camera.ray_directions(col + 0.5 * step, rows)
            rays[side] = _EdgeRays(directions, _occluded(depth_m, rows, col, step,
                                                         self.config.occlusion_margin))
        return _Edges(self.camera.origin, rays["left"], rays["right"], 1.0 / self.camera.k.fx)


class _Rejected(Exception):
    pass


@dataclass
class _Component:
    mask: np.ndarray   # bool, the component's bounding box
    x0: int
    y0: int


@dataclass
class _EdgeRays:
    directions: np.ndarray   # (n, 3) in base_link, optical z = 1 (origin + t d is at depth t)
    occluded: np.ndarray     # (n,) bool: something closer is right outside this end


@dataclass
class _Edges:
    origin: np.ndarray
    left: _EdgeRays
    right: _EdgeRays
    pixel_angle: float       # rad per pixel (1 / fx)


@dataclass
class _Fit:
    shape: str
    centre_xy: np.ndarray
    yaw: float
    footprint: tuple       # lengths along the local x and y axes (cylinder: 2r, 2r)
    residual: float
    partial: bool = False  # an end of the outline was hidden: the footprint is what is seen


def _consistent_depth(depth_m, comp, rows, cols, jump):
    """True where a pixel's depth is within `jump` of the median depth of its 5x5 neighbours in
    the component (edge pixels carry the colour of the object and the depth behind it)."""
    h, w = comp.mask.shape
    crop = depth_m[comp.y0:comp.y0 + h, comp.x0:comp.x0 + w].copy()
    crop[~comp.mask | (crop <= 0)] = np.inf   # sorts last, like "no neighbour"
    padded = np.pad(crop, 2, constant_values=np.inf)
    windows = np.lib.stride_tricks.sliding_window_view(padded, (5, 5))
    neighbours = np.sort(windows[rows - comp.y0, cols - comp.x0].reshape(len(rows), 25), axis=1)
    count = np.isfinite(neighbours).sum(axis=1)
    own = depth_m[rows, cols]
    ok = (own > 0) & (count > 0)
    lower = np.take_along_axis(neighbours, np.maximum((count - 1) // 2, 0)[:, None], axis=1)[:, 0]
    upper = np.take_along_axis(neighbours, np.maximum(count // 2, 0)[:, None], axis=1)[:, 0]
    with np.errstate(invalid="ignore"):
        median = 0.5 * (lower + upper)
        return ok & (np.abs(own - median) <= jump)


def _occluded(depth_m, rows, cols, step, margin):
    """True where one of the two pixels beyond an end (cols + step, cols + 2 step) reads a depth
    closer than the end's own pixels (the end and two inside it) by `margin`: the end is an
    occlusion edge, not the object's outline. Ends at the image border count as occluded."""
    h, w = depth_m.shape
    inner = np.stack([depth_m[rows, np.clip(cols - k * step, 0, w - 1)] for k in range(3)])
    reference = inner.max(axis=0)          # 0 when none of them has a reading
    hidden = np.zeros(len(rows), bool)
    for k in (1, 2):
        c = cols + k * step
        inside = (c >= 0) & (c < w)
        outside = np.where(inside, depth_m[rows, np.clip(c, 0, w - 1)], 0.0)
        hidden |= inside & (outside > 0) & (outside < reference - margin)
    at_border = (cols + step < 0) | (cols + step >= w)
    return hidden | at_border


def _top_height(z, bandwidth):
    """The highest dense layer of z: mean shift with a flat window of +-bandwidth/2 started at the
    98th percentile (the top face; the sides below only thin out towards it)."""
    height = float(np.percentile(z, 98))
    half = 0.5 * bandwidth
    for _ in range(20):
        near = z[np.abs(z - height) <= half]
        if near.size == 0:
            break
        updated = float(near.mean())
        if abs(updated - height) < 1e-5:
            return updated
        height = updated
    return height


# ---- the box: an L of two visible faces ---------------------------------------------------------

def _fit_box(xy, edges, camera_origin, z_range, cfg):
    faces = _fit_l_shape(xy, camera_origin[:2])
    if faces is None:
        return None
    normals, offsets, residual = faces
    # Along each face the box runs from the crease (the other face's plane) to an end, which a
    # silhouette ray grazes: cut the rays with the face and measure from the crease.
    reaches = {}
    for rays in (edges.left, edges.right):
        points, face = _cut_with_faces(edges.origin, rays, normals, offsets, z_range, cfg.side_margin)
        if points is not None:
            other = 1 - face
            reaches[other] = max(reaches.get(other, 0.0),
                                 _robust_mean(offsets[other] - points @ normals[other]))
    # An end that is hidden (or at the image border): what the side points show, a lower bound.
    partial = False
    for k in (0, 1):
        if k not in reaches:
            across = offsets[k] - xy @ normals[k]
            on_other_face = np.abs(offsets[1 - k] - xy @ normals[1 - k]) < np.abs(across)
            if on_other_face.sum() < 3:
                return None
            reaches[k] = float(np.percentile(across[on_other_face], 97))
            partial = True
    d0, d1 = reaches[0], reaches[1]   # sizes along normals[0] and normals[1]
    if not (d0 > 0.005 and d1 > 0.005):
        return None
    centre = normals[0] * (offsets[0] - 0.5 * d0) + normals[1] * (offsets[1] - 0.5 * d1)
    yaw, footprint = _canonical_yaw(math.atan2(normals[0][1], normals[0][0]), (d0, d1))
    return _Fit("box", centre, yaw, footprint, residual, partial)


def _canonical_yaw(yaw, footprint):
    """The same rectangle with its yaw in [-45, 45] degrees (a quarter turn swaps the sides)."""
    quarter = math.pi / 2
    turns = round(yaw / quarter)
    yaw -= turns * quarter
    return yaw, (footprint if turns % 2 == 0 else footprint[::-1])


def _fit_l_shape(xy, camera_xy, coarse_deg=3.0, fine_deg=0.1, search_points=300):
    """The two visible faces of an upright box as lines n_k . p = f_k with unit normals n_k
    pointing to the camera: orientation by search over [0, 90) degrees (on at most
    `search_points` of the points), then least squares per face on all of them."""
    if len(xy) < 10:
        return None
    toward = camera_xy - xy.mean(axis=0)
    sample = xy[::max(1, len(xy) // search_points)]

    def cost(angles):
        c, s = np.cos(angles), np.sin(angles)
        n0 = np.stack([c, s], axis=1)
        n1 = np.stack([-s, c], axis=1)
        n0 *= np.sign(n0 @ toward)[:, None] + (n0 @ toward == 0)[:, None]
        n1 *= np.sign(n1 @ toward)[:, None] + (n1 @ toward == 0)[:, None]
        s0, s1 = sample @ n0.T, sample @ n1.T              # (n_points, n_angles)
        f0, f1 = _upper_quantile(s0), _upper_quantile(s1)
        distance = np.minimum(np.abs(f0 - s0), np.abs(f1 - s1))
        return np.mean(np.minimum(distance, 0.03) ** 2, axis=0), n0, n1

    best, step = 0.0, 90.0
    for resolution in (coarse_deg, 0.5, fine_deg):   # each pass searches the last one's cell
        angles = best + np.radians(np.arange(-step / 2, step / 2 + 1e-9, resolution))
        costs, n0s, n1s = cost(angles)
        i = int(np.argmin(costs))
        best, step = angles[i], 2 * resolution
    normals = [n0s[i], n1s[i]]
    along = xy @ np.stack(normals).T                       # (n_points, 2)
    offsets = _upper_quantile(along)
    for _ in range(5):   # least squares per face on the points nearer to it, 3-sigma inliers
        distance = offsets - along
        nearer = np.argmin(np.abs(distance), axis=1)
        moved = 0.0
        for k in (0, 1):
            own = distance[nearer == k, k]
            if own.size < 3:
                return None
            median = np.median(own)
            spread = 3.0 * max(1.4826 * np.median(np.abs(own - median)), 1e-3)
            shift = float(own[np.abs(own - median) <= spread].mean())
            offsets[k] -= shift
            moved = max(moved, abs(shift))
        if moved < 1e-5:
            break
    distance = np.min(np.abs(offsets - along), axis=1)
    return normals, [float(offsets[0]), float(offsets[1])], _rms(distance)


def _cut_with_faces(origin, rays, normals, offsets, z_range, margin):
    """Points where unoccluded silhouette rays enter the L (the later of the two face planes,
    as for any ray entering a convex body through faces that face it), on the sides only; and the
    face most of them lie on. (None, None) when no ray qualifies."""
    d = rays.directions
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.stack([(offsets[k] - normals[k] @ origin[:2]) / (d[:, :2] @ normals[k]) for k in (0, 1)])
    t[~np.isfinite(t)] = -np.inf
    face = np.argmax(t, axis=0)
    depth = t[face, np.arange(len(d))]
    points = origin + depth[:, None] * d
    usable = ~rays.occluded & (depth > 0) & (points[:, 2] > z_range[0] + margin) & \
        (points[:, 2] < z_range[1] - margin)
    if usable.sum() < 3:
        return None, None
    main = int(np.bincount(face[usable], minlength=2).argmax())
    chosen = usable & (face == main)
    return points[chosen, :2], main


# ---- the cylinder: an arc and two tangents ------------------------------------------------------

def _fit_cylinder(xy, edges, z_range, cfg, iterations=15):
    """Circle (centre, radius) through the side points and tangent to the silhouette rays."""
    centre, radius = _algebraic_circle(xy)
    if centre is None:
        return None
    origin = edges.origin
    lines = []   # per silhouette side: ray directions and their unit xy directions
    for rays in (edges.left, edges.right):
        directions = rays.directions[~rays.occluded]
        if len(directions):
            lines.append((directions, directions[:, :2] / np.linalg.norm(directions[:, :2], axis=1,
                                                                         keepdims=True)))
    for _ in range(iterations):
        residuals, jacobians, weights = [], [], []
        offset = xy - centre
        dist = np.linalg.norm(offset, axis=1)
        dist = np.maximum(dist, 1e-9)
        r_points = dist - radius
        sigma_points = max(1.4826 * np.median(np.abs(r_points)), 1e-3)
        keep = np.abs(r_points) < 3 * sigma_points
        residuals.append(r_points[keep])
        jacobians.append(np.column_stack([-offset[keep] / dist[keep, None], -np.ones(keep.sum())]))
        weights.append(np.full(keep.sum(), 1.0 / sigma_points))
        for directions, u in lines:
            rel = centre - origin[:2]
            cross = u[:, 0] * rel[1] - u[:, 1] * rel[0]
            along = _tangent_heights(origin, directions, centre)
            on_sides = (along > z_range[0] + cfg.side_margin) & (along < z_range[1] - cfg.side_margin)
            if not on_sides.any():
                continue
            sign = np.sign(cross[on_sides])
            residuals.append(np.abs(cross[on_sides]) - radius)
            jacobians.append(np.column_stack([sign * -u[on_sides, 1], sign * u[on_sides, 0],
                                              -np.ones(on_sides.sum())]))
            # A silhouette ray is exact up to where the edge falls in its pixel: 0.3 px RMS.
            pixel = np.linalg.norm(rel) * edges.pixel_angle
            weights.append(np.full(on_sides.sum(), 1.0 / max(0.3 * pixel, 5e-4)))
        r = np.concatenate(residuals)
        J = np.vstack(jacobians)
        w = np.concatenate(weights)
        step, *_ = np.linalg.lstsq(J * w[:, None], -r * w, rcond=None)
        centre = centre + step[:2]
        radius = radius + step[2]
        if not (np.all(np.isfinite(centre)) and 0 < radius < 5.0):
            return None
        if np.linalg.norm(step) < 1e-5:   # 10 um
            break
    residual = _rms(np.linalg.norm(xy - centre, axis=1) - radius)
    return _Fit("cylinder", centre, 0.0, (2 * radius, 2 * radius), residual)


def _tangent_heights(origin, directions, centre):
    """z where each ray comes closest (in xy) to a vertical axis through `centre`."""
    d = directions[:, :2]
    t = ((centre - origin[:2]) @ d.T) / np.sum(d * d, axis=1)
    return origin[2] + t * directions[:, 2]


def _algebraic_circle(xy):
    """Kasa's fit: x^2 + y^2 + D x + E y + F = 0 in least squares."""
    if len(xy) < 3:
        return None, None
    A = np.column_stack([xy, np.ones(len(xy))])
    b = -np.sum(xy ** 2, axis=1)
    (D, E, F), *_ = np.linalg.lstsq(A, b, rcond=None)
    centre = np.array([-D / 2, -E / 2])
    r2 = centre @ centre - F
    if not r2 > 0:
        return None, None
    return centre, math.sqrt(r2)


def _upper_quantile(values, q=0.95):
    """The q quantile of each column (a robust maximum: a few outliers do not move it)."""
    k = min(int(q * (len(values) - 1)), len(values) - 1)
    return np.partition(values, k, axis=0)[k]


def _robust_mean(values):
    median = np.median(values)
    spread = 3.0 * max(1.4826 * np.median(np.abs(values - median)), 1e-4)
    return float(values[np.abs(values - median) <= spread].mean())


def _rms(values):
    return float(np.sqrt(np.mean(np.square(values)))) if len(values) else float("inf")
