"""The rig's cameras behind one interface: RGB, depth aligned to the colour image (metres; 0 where the
sensor saw nothing), the colour intrinsics K and the extrinsics T_base_cam (the optical frame in robot0's
base frame, from the calibration file). `RealSenseSource` reads D405s through pyrealsense2, with the
intrinsics the device reports; `SimulatedSource` renders a MuJoCo scene of the objects the rig config
lists, from the same extrinsics, for tests and for developing on the simulated rig.
"""

from __future__ import annotations

import abc
import math

import numpy as np

from worker.rig.config import CameraConfig, ConfigError, RigConfig

MAX_SIM_DEPTH_M = 10.0


class CameraUnavailable(RuntimeError):
    """A camera cannot be opened or stopped delivering frames (an infrastructure failure)."""


class CameraSource(abc.ABC):
    def __init__(self, config: RigConfig):
        self.config = config

    @abc.abstractmethod
    def capture(self, name: str) -> dict:
        """{"cam", "rgb" (HxWx3 uint8), "depth" (HxW float32, m), "K" (3x3), "T_base_cam" (4x4)}"""

    def capture_all(self) -> dict[str, dict]:
        return {camera.name: self.capture(camera.name) for camera in self.config.cameras}

    def close(self) -> None:
        pass


def make_source(config: RigConfig) -> CameraSource:
    return SimulatedSource(config) if config.camera_source == "simulated" else RealSenseSource(config)


class RealSenseSource(CameraSource):
    """One pipeline per D405, colour and depth at the configured size, depth aligned to colour."""

    WAIT_MS = 2000

    def __init__(self, config: RigConfig):
        super().__init__(config)
        import pyrealsense2 as rs

        self.rs = rs
        self.pipelines: dict[str, tuple] = {}
        connected = {device.get_info(rs.camera_info.serial_number) for device in rs.context().query_devices()}
        try:
            for camera in config.cameras:
                if camera.serial is None:
                    raise ConfigError(f"camera {camera.name!r} has no 'serial' in the rig config")
                if camera.serial not in connected:
                    raise CameraUnavailable(f"camera {camera.name!r}: no RealSense with serial {camera.serial} is "
                                            f"connected (found: {', '.join(sorted(connected)) or 'none'})")
                self.pipelines[camera.name] = self._start(camera)
        except Exception:
            self.close()
            raise

    def _start(self, camera: CameraConfig) -> tuple:
        rs = self.rs
        pipeline, settings = rs.pipeline(), rs.config()
        settings.enable_device(camera.serial)
        settings.enable_stream(rs.stream.color, camera.width, camera.height, rs.format.rgb8, camera.fps)
        settings.enable_stream(rs.stream.depth, camera.width, camera.height, rs.format.z16, camera.fps)
        profile = pipeline.start(settings)
        depth_scale = profile.get_device().first_depth_sensor().get_depth_scale()
        intrinsics = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        K = np.array([[intrinsics.fx, 0.0, intrinsics.ppx], [0.0, intrinsics.fy, intrinsics.ppy], [0.0, 0.0, 1.0]])
        return pipeline, rs.align(rs.stream.color), depth_scale, K

    def capture(self, name: str) -> dict:
        camera = self.config.camera(name)
        pipeline, align, depth_scale, K = self.pipelines[name]
        try:
            frames = align.process(pipeline.wait_for_frames(self.WAIT_MS))
        except RuntimeError as exc:
            raise CameraUnavailable(f"camera {name!r} delivered no frame: {exc}") from None
        color, depth = frames.get_color_frame(), frames.get_depth_frame()
        if not color or not depth:
            raise CameraUnavailable(f"camera {name!r} delivered an incomplete frame")
        return {"cam": name, "rgb": np.asanyarray(color.get_data()).copy(),
                "depth": (np.asanyarray(depth.get_data()).astype(np.float32) * depth_scale),
                "K": K.copy(), "T_base_cam": camera.T_base_cam.copy()}

    def close(self) -> None:
        for pipeline, *_ in self.pipelines.values():
            try:
                pipeline.stop()
            except RuntimeError:
                pass
        self.pipelines.clear()


class SimulatedSource(CameraSource):
    """A static MuJoCo scene: a table top and the config's `scene.objects`, seen from each configured camera
    (square frames of `scene.size` pixels, vertical field of view `scene.fovy_deg`). The arms are not drawn:
    the scene is what the cameras would see before the program starts."""

    def __init__(self, config: RigConfig):
        super().__init__(config)
        import mujoco

        from worker.backends.render import OffscreenRenderer

        self.mujoco = mujoco
        self.size = int(config.scene.get("size", 256))
        self.fovy = float(config.scene.get("fovy_deg", 58.0))
        self.model = mujoco.MjModel.from_xml_string(scene_xml(config, self.size, self.fovy))
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        self.renderer = OffscreenRenderer(self.model, self.size)

    def capture(self, name: str) -> dict:
        camera = self.config.camera(name)
        cam_id = self.model.camera(name).id
        rgb = self.renderer.rgb(self.data, cam_id)
        depth, _ = self.renderer.depth_and_segmentation(self.data, cam_id)
        depth = np.where(depth < MAX_SIM_DEPTH_M, depth, 0.0).astype(np.float32)
        f = 0.5 * self.size / math.tan(math.radians(self.fovy) / 2)
        c = (self.size - 1) / 2
        K = np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])
        return {"cam": name, "rgb": rgb, "depth": depth, "K": K, "T_base_cam": camera.T_base_cam.copy()}


def scene_xml(config: RigConfig, size: int, fovy: float) -> str:
    table = config.scene.get("table", {"pos": [0.3, -0.3, -0.01], "size": [0.6, 0.7, 0.01]})
    bodies = [f'<geom name="table" type="box" pos="{_v(table["pos"])}" size="{_v(table["size"])}" '
              f'rgba="0.55 0.45 0.35 1"/>']
    for item in config.scene.get("objects", []):
        bodies.append(f'<geom name="{item["name"]}" type="{item.get("type", "box")}" pos="{_v(item["pos"])}" '
                      f'size="{_v(item["size"])}" rgba="{_v(item.get("rgba", [0.8, 0.1, 0.1, 1]))}"/>')
    for camera in config.cameras:
        R, t = camera.T_base_cam[:3, :3], camera.T_base_cam[:3, 3]
        # A MuJoCo camera looks down its -z with y up; the optical frame looks down +z with y down.
        xyaxes = np.concatenate([R[:, 0], -R[:, 1]])
        bodies.append(f'<camera name="{camera.name}" pos="{_v(t)}" xyaxes="{_v(xyaxes)}" fovy="{fovy}"/>')
    return (f'<mujoco><visual><global offwidth="{size}" offheight="{size}"/></visual><worldbody>'
            f'<light pos="0.3 -0.3 1.5" dir="0 0 -1" directional="true"/>{"".join(bodies)}</worldbody></mujoco>')


def _v(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)
