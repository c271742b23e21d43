"""The 2D view: the image plane in the scene that shows a tab's rendered frame.

The image (drawn by :mod:`app.server.scene.drawers`) is shown on a plane in the scene (not as the
stretched background image), so scene-node events on it (``on_click``, ``on_drag``) give world points
that map to exact image pixels at any window size: :meth:`View2D.world_to_pixel` /
:meth:`View2D.pixel_to_world`.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from app.server.scene.drawers import DisplayImage, identity_mapping

if TYPE_CHECKING:
    import viser

# --------------------------------------------------------------------------------------------------
# The image plane in the scene
# --------------------------------------------------------------------------------------------------

VIEW2D_ROOT = "/view2d"
PLANE_HEIGHT_M = 1.0  # the plane is 1 unit high; its width follows the image aspect
# The plane's frame is an OpenCV camera frame (x right, y down, z forward, as viser draws images)
# turned so that it stands upright in viser's z-up world, facing a viewer on the -Y side.
R_WORLD_VIEW2D = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


class View2D:
    """The 2D view of one tab: the rendered frame on an upright plane centred at the world origin.

    Pixel ``(u, v)`` (top-left origin, in displayed-image pixels) sits at plane-local
    ``x = (u / W - 0.5) * width_m``, ``y = (v / H - 0.5) * height_m``, ``z = 0`` (world: ``X = x``,
    ``Z = -y``). Extension code (box drawing) hangs its nodes under :attr:`root` (plane-local
    coordinates) and uses :meth:`pixel_to_local` / :meth:`world_to_pixel`; :attr:`plane` takes
    ``on_click`` / ``on_drag`` callbacks, whose positions are world coordinates.
    """

    def __init__(self, client: viser.ClientHandle, *, jpeg_quality: int = 80) -> None:
        import viser.transforms as vtf

        self.client = client
        self.jpeg_quality = jpeg_quality
        self.root = client.scene.add_frame(
            VIEW2D_ROOT, show_axes=False, wxyz=vtf.SO3.from_matrix(R_WORLD_VIEW2D).wxyz
        )
        self.size: tuple[int, int] = (0, 0)  # displayed image (width, height) in pixels
        self.plane: viser.ImageHandle | None = None
        self.display: DisplayImage | None = None
        self._lock = threading.Lock()
        self.on_plane_created: list[Callable[[viser.ImageHandle], None]] = []
        self.fitted = False

    @property
    def width_m(self) -> float:
        w, h = self.size
        return PLANE_HEIGHT_M * w / h if h else PLANE_HEIGHT_M

    def pixel_to_local(self, uv: np.ndarray) -> np.ndarray:
        """Displayed-image pixels ``(N, 2)`` -> plane-local points ``(N, 3)`` (children of :attr:`root`)."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        w, h = self.size
        x = (uv[:, 0] / max(w, 1) - 0.5) * self.width_m
        y = (uv[:, 1] / max(h, 1) - 0.5) * PLANE_HEIGHT_M
        return np.stack([x, y, np.zeros_like(x)], axis=1)

    def local_to_pixel(self, xyz: np.ndarray) -> np.ndarray:
        p = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        w, h = self.size
        u = (p[:, 0] / self.width_m + 0.5) * w
        v = (p[:, 1] / PLANE_HEIGHT_M + 0.5) * h
        return np.stack([u, v], axis=1)

    def pixel_to_world(self, uv: np.ndarray) -> np.ndarray:
        return self.pixel_to_local(uv) @ R_WORLD_VIEW2D.T

    def world_to_pixel(self, xyz: np.ndarray) -> np.ndarray:
        return self.local_to_pixel(np.asarray(xyz, dtype=np.float64).reshape(-1, 3) @ R_WORLD_VIEW2D)

    def world_to_frame_pixel(self, xyz: np.ndarray) -> np.ndarray:
        """World point on the plane -> pixel of the recording's own (raw) image."""
        uv = self.world_to_pixel(xyz)
        return self.display.to_frame(uv) if self.display is not None else uv

    def frame_pixel_to_world(self, uv: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        disp = self.display.to_display(uv) if self.display is not None else uv
        return self.pixel_to_world(disp)

    def show(self, disp: DisplayImage) -> None:
        """Send the rendered image; the plane is re-created only when the image size changes."""
        img = disp.image
        h, w = img.shape[:2]
        created = False
        with self._lock:
            self.display = disp
            if self.plane is None or (w, h) != self.size:
                self.size = (w, h)
                if self.plane is not None:
                    self.plane.remove()
                self.plane = self.client.scene.add_image(
                    f"{VIEW2D_ROOT}/image",
                    img,
                    render_width=self.width_m,
                    render_height=PLANE_HEIGHT_M,
                    format="jpeg",
                    jpeg_quality=self.jpeg_quality,
                    cast_shadow=False,
                    receive_shadow=False,
                )
                created = True
            else:
                self.plane.image = img
        if created:
            plane = self.plane
            for cb in list(self.on_plane_created):
                cb(plane)
            if not self.fitted:
                self.fit_camera()

    def show_jpeg(self, data: bytes, size: tuple[int, int]) -> bool:
        """Send an already-encoded JPEG of the raw frame as is; ``False`` if the plane must be
        (re)created first (then call :meth:`show`)."""
        with self._lock:
            if self.plane is None or size != self.size:
                return False
            self.display = DisplayImage(
                np.zeros((0, 0, 3), np.uint8), None, identity_mapping, identity_mapping, False
            )
            self.plane._format = "jpeg"
            self.plane._data = data
        return True

    @property
    def visible(self) -> bool:
        return bool(self.root.visible)

    @visible.setter
    def visible(self, value: bool) -> None:
        self.root.visible = value

    @staticmethod
    def fit_distance(width_m: float, aspect: float, fov_rad: float) -> float:
        """How far in front of the image plane the camera must stand to show all of it (letterboxed)."""
        half = np.tan(fov_rad / 2.0)
        d_h = (PLANE_HEIGHT_M / 2.0) / half
        d_w = (width_m / 2.0) / (half * aspect)
        return float(max(d_h, d_w) * 1.03)

    def fit_camera(self, aspect: float | None = None, fov_rad: float | None = None) -> None:
        """Point the tab's camera straight at the image so that it fills the view (letterboxed)."""
        cam = self.client.camera
        try:
            aspect = aspect or float(cam.aspect)
            fov = fov_rad or float(cam.fov)
        except (AssertionError, AttributeError, ZeroDivisionError):
            aspect, fov = 16 / 9, float(np.deg2rad(50.0))
        if not np.isfinite(aspect) or aspect <= 0:
            aspect = 16 / 9
        if not np.isfinite(fov) or fov <= 0:
            fov = float(np.deg2rad(50.0))
        d = self.fit_distance(self.width_m, aspect, fov)
        self.fitted = self.size != (0, 0)
        # position before look-at: viser moves the look-at point with the position (keeping the view
        # direction), so the other order left a tab whose camera was still at the browser's default
        # looking past the image (look-at (-3, -3.7, -3): a black view, 3 of 8 new tabs)
        with self.client.atomic():
            cam.up_direction = (0.0, 0.0, 1.0)
            cam.position = (0.0, -float(d), 0.0)
            cam.look_at = (0.0, 0.0, 0.0)
