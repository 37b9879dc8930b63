"""Frames of a demonstration's own model (its MJCF, `model_file`), read without a simulator: where each
robot's base stands in the world, and how a robosuite hand body is turned from the grip site the API
reports. Quaternions here are MuJoCo's and the API's (w, x, y, z) unless a name says xyzw."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


class ModelError(ValueError):
    """The model file lacks what a conversion needs; the message says what."""


@dataclass(frozen=True)
class Pose:
    pos: np.ndarray  # (3,)
    R: np.ndarray  # (3, 3)

    def then(self, other: "Pose") -> "Pose":
        """This pose followed by `other`, expressed in this pose's frame."""
        return Pose(self.pos + self.R @ other.pos, self.R @ other.R)


IDENTITY = Pose(np.zeros(3), np.eye(3))


def wxyz_to_matrix(quat: np.ndarray) -> np.ndarray:
    """(..., 4) (w, x, y, z) quaternions to (..., 3, 3) rotation matrices."""
    quat = np.asarray(quat, dtype=np.float64)
    return Rotation.from_quat(quat[..., [1, 2, 3, 0]]).as_matrix()


def matrix_to_wxyz(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations to (w, x, y, z) quaternions with w >= 0 (the sign MuJoCo's mju_mat2Quat gives)."""
    xyzw = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat()
    wxyz = xyzw[..., [3, 0, 1, 2]]
    return np.where(wxyz[..., :1] < 0, -wxyz, wxyz)


class Model:
    """The bodies and sites of an MJCF string, with each one's pose relative to its parent."""

    def __init__(self, model_file: str | None):
        if not model_file:
            raise ModelError("the file keeps no model_file (MJCF) to find the robots' frames in")
        try:
            root = ET.fromstring(model_file)
        except ET.ParseError as exc:
            raise ModelError(f"its model_file is not MJCF ({exc})") from None
        self.world = root.find("worldbody")
        if self.world is None:
            raise ModelError("its model_file has no worldbody")
        self.parents = {child: parent for parent in self.world.iter() for child in parent}

    def _named(self, tag: str, name: str) -> ET.Element:
        found = next((e for e in self.world.iter(tag) if e.get("name") == name), None)
        if found is None:
            raise ModelError(f"its model_file has no {tag} named {name!r}")
        return found

    def world_pose(self, body: str) -> Pose:
        """A body's pose in the world frame (the model's initial configuration: joints at zero, which a
        robot's base, attached to the world by no joint, does not depend on)."""
        element = self._named("body", body)
        if element.find("joint") is not None or element.find("freejoint") is not None:
            raise ModelError(f"{body!r} moves on a joint: its pose is not fixed by the model")
        chain = []
        while element is not self.world:
            chain.append(element)
            element = self.parents[element]
            if element is not self.world and (element.find("joint") is not None or element.find("freejoint") is not None):
                raise ModelError(f"{body!r} hangs below a joint: its pose is not fixed by the model")
        pose = IDENTITY
        for element in reversed(chain):
            pose = pose.then(_local(element))
        return pose

    def site_in_body(self, body: str, site_suffix: str) -> Pose:
        """The pose, in `body`'s frame, of the one site below it whose name ends with `site_suffix`
        (fixed, provided no joint lies between them)."""
        top = self._named("body", body)
        sites = [s for s in top.iter("site") if (s.get("name") or "").endswith(site_suffix)]
        if len(sites) != 1:
            raise ModelError(f"{body!r} holds {len(sites)} sites named *{site_suffix}, not one")
        element, pose = sites[0], IDENTITY
        while element is not top:
            if element.tag == "body" and element.find("joint") is not None:
                raise ModelError(f"a joint lies between {body!r} and its {site_suffix}")
            pose = _local(element).then(pose)
            element = self.parents[element]
        return pose


def _local(element: ET.Element) -> Pose:
    for unsupported in ("euler", "axisangle", "xyaxes", "zaxis"):
        if element.get(unsupported) is not None:
            raise ModelError(f"{element.get('name')!r} gives its orientation as {unsupported}, which is not read here")
    pos = np.array([float(v) for v in (element.get("pos") or "0 0 0").split()])
    quat = np.array([float(v) for v in (element.get("quat") or "1 0 0 0").split()])
    return Pose(pos, wxyz_to_matrix(quat / np.linalg.norm(quat)))
