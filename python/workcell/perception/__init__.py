"""Perception of the cell: obstacles from the Kinect's RGB-D stream (thesis section 7.4, Fig. 7.7).

- `camera`: the pinhole model (intrinsics from the image messages, the pose from FRAMES through
  workcell.frames) and decoding of `image_t` / `depth_image_t`;
- `obstacles`: `ObstacleDetector`, transport-free: colour segmentation (OpenCV, HSV), depth
  back-projection into base_link and fitting of upright box and cylinder primitives;
- `node`: the process, KINECT_RGB + KINECT_DEPTH in, OBSTACLES out (`python -m
  workcell.perception.node --help`).

docs/perception.md describes the method, its parameters and the measured figures.
"""
