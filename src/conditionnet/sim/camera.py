"""The scene's cameras: their default poses and the renderer that draws them (TinyRenderer or EGL)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import SceneConfig
from .pybullet_output import suppress_c_stdout


@dataclass
class CameraPose:
    eye: tuple[float, float, float]
    target: tuple[float, float, float]


#: Camera poses before the per-episode jitter (names as in `config.CAMERA_NAMES`).
DEFAULT_CAMERAS = {
    "front": CameraPose(eye=(1.22, 0.04, 1.2), target=(0.44, 0.02, 0.77)),
    "side": CameraPose(eye=(0.75, 0.8, 1.25), target=(0.47, -0.02, 0.7)),
}


class Renderer:
    """Draws the RGB frames of one PyBullet client: EGL when asked for and loadable, else TinyRenderer."""

    def __init__(self, p, client: int, config: SceneConfig):
        self.p, self.client, self.config = p, client, config
        self.name = "tiny"
        self._mode = p.ER_TINY_RENDERER
        self._egl_plugin = None
        if config.renderer in ("egl", "auto"):
            self._try_egl()

    def _try_egl(self) -> None:
        p = self.p
        try:
            import pkgutil

            egl = pkgutil.get_loader("eglRenderer")
            if egl is None:
                raise RuntimeError("no eglRenderer module")
            with suppress_c_stdout():
                plugin = p.loadPlugin(egl.get_filename(), "_eglRendererPlugin", physicsClientId=self.client)
            if plugin < 0:
                raise RuntimeError("plugin did not load")
            self._egl_plugin = plugin
            self._mode = p.ER_BULLET_HARDWARE_OPENGL
            self.name = "egl"
        except Exception:
            if self.config.renderer == "egl":
                raise RuntimeError(
                    "SceneConfig.renderer='egl' but the EGL plugin could not be loaded; install "
                    "libegl1 libegl-mesa0 libgl1-mesa-dri or use renderer='tiny'"
                ) from None

    def render(self, cameras: dict[str, CameraPose], light_direction) -> dict[str, np.ndarray]:
        """One RGB frame (H x W x 3 uint8) per camera, in `cameras` order."""
        p = self.p
        h, w = self.config.image_size
        proj = p.computeProjectionMatrixFOV(self.config.fov_deg, w / h, 0.05, 5.0)
        out = {}
        for name, cam in cameras.items():
            view = p.computeViewMatrix(cam.eye, cam.target, [0, 0, 1])
            img = p.getCameraImage(
                w,
                h,
                view,
                proj,
                renderer=self._mode,
                shadow=1 if self.config.shadows else 0,
                lightDirection=list(light_direction),
                lightAmbientCoeff=0.55 * self.config.looks.light,
                lightDiffuseCoeff=0.5 * self.config.looks.light,
                lightSpecularCoeff=0.05,
                flags=p.ER_NO_SEGMENTATION_MASK,
                physicsClientId=self.client,
            )
            rgba = np.asarray(img[2], dtype=np.uint8).reshape(h, w, 4)
            out[name] = np.ascontiguousarray(rgba[:, :, :3])
        return out
