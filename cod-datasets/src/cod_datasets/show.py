"""``cod data show``: a frame's image with its 2D boxes and projected 3D boxes, over a bird's-eye
panel with the points and the 3D boxes — one colour per object in both panels."""

from __future__ import annotations

import colorsys
import os

import cv2
import numpy as np

from cod_core.errors import CodInputError
from cod_core.geometry import BOX_EDGES, NEAR_PLANE, box_corners, lidar_to_rect, rect_to_image
from cod_core.structures import Frame
from cod_datasets.fileio import atomic_write_bytes


def object_colours(n: int) -> np.ndarray:
    """(n, 3) uint8 RGB colours, well apart in hue (golden-angle steps)."""
    return np.array(
        [
            [int(255 * c) for c in colorsys.hsv_to_rgb((0.11 + i * 0.618034) % 1.0, 0.85, 1.0)]
            for i in range(n)
        ],
        np.uint8,
    ).reshape(n, 3)


#: the largest pixel coordinate drawn: a shape reaching farther (a label 1e30 m away, finite
#: as float32) is left out of the picture; as OpenCV's int coordinates it would overflow
_MAX_PIXEL = 1e6


def _pixels(xy: np.ndarray) -> np.ndarray | None:
    """``xy`` (..., 2) rounded to int32 pixels; None when a value is not finite or too far."""
    xy = np.asarray(xy, np.float64)
    if not (np.isfinite(xy).all() and (np.abs(xy) <= _MAX_PIXEL).all()):
        return None
    return np.round(xy).astype(np.int32)


def _draw_projected_box(
    image: np.ndarray, box: np.ndarray, frame: Frame, colour: tuple[int, int, int]
) -> None:
    corners = lidar_to_rect(box_corners(box[None].astype(np.float64))[0], frame.calib)
    uv, _ = rect_to_image(corners, frame.calib)
    for a, b in BOX_EDGES:
        za, zb = corners[a, 2], corners[b, 2]
        if za < NEAR_PLANE and zb < NEAR_PLANE:
            continue
        pa, pb = corners[a], corners[b]
        if za < NEAR_PLANE or zb < NEAR_PLANE:  # clip the edge at the near plane
            t = (NEAR_PLANE - za) / (zb - za)
            cut = pa + t * (pb - pa)
            uv_cut, _ = rect_to_image(cut[None], frame.calib)
            ua, ub = (uv_cut[0], uv[b]) if za < NEAR_PLANE else (uv[a], uv_cut[0])
        else:
            ua, ub = uv[a], uv[b]
        ends = _pixels(np.stack([ua, ub]))
        if ends is None:
            continue
        front = {a, b} <= {0, 1, 4, 5}
        cv2.line(image, tuple(ends[0].tolist()), tuple(ends[1].tolist()), colour,
                 2 if front else 1, cv2.LINE_AA)  # fmt: skip


def draw_camera(frame: Frame, colours: np.ndarray) -> np.ndarray:
    """RGB image with each object's 2D box (dashed look: thick corners) and projected 3D box."""
    image = frame.image.copy()
    ann = frame.annotations
    if ann is None:
        return image
    for box in np.asarray(ann.dontcare_boxes2d):
        corners = _pixels(box.reshape(2, 2))
        if corners is not None:
            x1, y1, x2, y2 = corners.reshape(4).tolist()
            cv2.rectangle(image, (x1, y1), (x2, y2), (160, 160, 160), 1)
    for i in range(len(ann)):
        colour = tuple(int(c) for c in colours[i])
        _draw_projected_box(image, np.asarray(ann.boxes3d[i]), frame, colour)
        corners = _pixels(np.asarray(ann.boxes2d[i]).reshape(2, 2))
        if corners is None:
            continue
        x1, y1, x2, y2 = corners.reshape(4).tolist()
        cv2.rectangle(image, (x1, y1), (x2, y2), colour, 1, cv2.LINE_AA)
        cv2.putText(
            image,
            f"{i}:{ann.names[i]}",
            (x1, max(y1 - 3, 10)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            colour,
            1,
            cv2.LINE_AA,
        )
    return image


def draw_bev(
    frame: Frame, colours: np.ndarray, *, width: int, height: int, x_range: tuple[float, float]
) -> np.ndarray:
    """Bird's-eye panel: LiDAR x (forward) to the right, y (left) up; points shaded by intensity."""
    x0, x1 = x_range
    scale = width / (x1 - x0)
    y1 = height / 2 / scale

    def to_px(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.stack([(x - x0) * scale, (y1 - y) * scale], axis=-1)

    panel = np.full((height, width, 3), 18, np.uint8)
    for r in range(int(np.ceil(x0 / 10)) * 10, int(x1) + 1, 10):
        c = int((r - x0) * scale)
        cv2.line(panel, (c, 0), (c, height - 1), (45, 45, 45), 1)
        cv2.putText(
            panel, f"{r} m", (c + 2, height - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (110, 110, 110), 1
        )
    # In float64 and tested before the cast to pixels: a finite float32 point far away
    # (x = 3e38) overflowed float32 and NumPy warned (overflow, invalid value in the cast).
    pts = np.asarray(frame.points, np.float64)
    xy = to_px(pts[:, 0], pts[:, 1])
    keep = (xy[:, 0] > -1) & (xy[:, 0] < width) & (xy[:, 1] > -1) & (xy[:, 1] < height)
    px = xy[keep].astype(int)  # truncation, as before: (-1, width) -> [0, width - 1]
    brightest = max(float(pts[:, 3].max()) if len(pts) else 1.0, 1e-6)
    level = np.clip(110 + 145 * pts[keep, 3] / brightest, 0, 255)
    panel[px[:, 1], px[:, 0]] = level.astype(np.uint8)[:, None]
    ann = frame.annotations
    if ann is not None:
        corners = box_corners(np.asarray(ann.boxes3d, np.float64))[:, :4, :2]  # bottom face
        for i in range(len(ann)):
            colour = tuple(int(c) for c in colours[i])
            poly = to_px(corners[i, :, 0], corners[i, :, 1])
            shape = _pixels(np.concatenate([poly, [(poly[0] + poly[1]) / 2, poly.mean(axis=0)]]))
            if shape is None:
                continue
            cv2.polylines(panel, [shape[:4]], True, colour, 1, cv2.LINE_AA)
            cv2.line(panel, tuple(shape[5].tolist()), tuple(shape[4].tolist()), colour, 1,
                     cv2.LINE_AA)  # fmt: skip
    origin = np.round(to_px(np.zeros(1), np.zeros(1))[0]).astype(int)
    cv2.circle(panel, tuple(origin), 3, (255, 255, 255), -1)
    return panel


def render_frame_view(frame: Frame) -> np.ndarray:
    """The composite picture (RGB): camera panel on top (when there is an image), BEV below."""
    n = 0 if frame.annotations is None else len(frame.annotations)
    colours = object_colours(max(n, 1))
    width = frame.image.shape[1] if frame.image is not None else 1242
    boxes = np.zeros((0, 7)) if frame.annotations is None else np.asarray(frame.annotations.boxes3d)
    far = max(float(boxes[:, 0].max()) + 8 if len(boxes) else 0.0, 50.0)
    near = min(-5.0, float(boxes[:, 0].min()) - 5) if len(boxes) else -5.0
    x_range = (max(near, -160.0), min(far, 160.0))  # a box 1e30 m away is out of the picture
    # Tall enough that every labelled object fits (lateral reach + 4 m), between 360 px and square.
    half_width = max(12.0, float(np.abs(boxes[:, 1]).max()) + 4.0) if len(boxes) else 12.0
    scale = width / (x_range[1] - x_range[0])
    height = int(np.clip(2 * half_width * scale, max(360, width * 3 // 10), width))
    bev = draw_bev(frame, colours, width=width, height=height, x_range=x_range)
    panels = [bev] if frame.image is None else [draw_camera(frame, colours), bev]
    title = np.full((22, width, 3), 0, np.uint8)
    cv2.putText(
        title,
        f"frame {frame.frame_id}: {n} objects, {len(frame.points)} points",
        (6, 15),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.5,
        (230, 230, 230),
        1,
        cv2.LINE_AA,
    )
    return np.concatenate([title, *panels], axis=0)


#: Picture formats by file extension (lower case): OpenCV's encoder extension and its options.
PICTURE_FORMATS: dict[str, tuple[str, list[int]]] = {
    ".png": (".png", []),
    ".jpg": (".jpg", [cv2.IMWRITE_JPEG_QUALITY, 92]),
    ".jpeg": (".jpg", [cv2.IMWRITE_JPEG_QUALITY, 92]),
}


def picture_format(out: str | os.PathLike[str]) -> tuple[str, list[int]]:
    """The encoder of ``out`` from its extension; :class:`CodInputError` for another one."""
    suffix = os.path.splitext(os.fspath(out))[1].lower()
    if suffix not in PICTURE_FORMATS:
        raise CodInputError(
            f"unknown picture format {suffix or '(no extension)'!r}; the name must end in "
            f"{', '.join(PICTURE_FORMATS)}",
            path=out,
        )
    return PICTURE_FORMATS[suffix]


def write_frame_view(frame: Frame, out: str | os.PathLike[str]) -> None:
    """Write :func:`render_frame_view` as a PNG or JPEG file (by ``out``'s extension), atomically."""
    extension, params = picture_format(out)
    picture = render_frame_view(frame)
    ok, data = cv2.imencode(extension, picture[..., ::-1], params)
    if not ok:  # pragma: no cover - OpenCV failure
        raise RuntimeError("could not encode the picture")
    atomic_write_bytes(out, data.tobytes())
