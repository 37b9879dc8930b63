"""Writing demonstrations in the robomimic / LIBERO HDF5 layout.

    data                attrs: env_args (JSON: env_name, type (robomimic's EnvType), env_kwargs, with the
                        arm controller the actions command as controller_configs), total, env, problem_info,
                        macros_image_convention ("opengl", as LIBERO writes it)
      demo_0            attrs: num_samples, model_file (MJCF), seed
        actions         (T, A)
        states          (T, 1 + nq + nv): time, qpos, qvel (robosuite's flattened MjSimState)
        rewards, dones  (T,)
        obs/<key>       robot0_eef_pos, robot0_eef_quat, robot0_gripper_qpos, robot0_joint_pos,
                        <camera>_image (T, H, W, 3) uint8, OpenGL-flipped (row 0 at the bottom) as
                        robosuite writes them
A real robot's recording (worker/rig/record.py) has no model_file and no states, and says so by
problem_info's `recorder`; its images are upright (macros_image_convention "opencv").
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from worker.backends import descriptor



@dataclass
class Episode:
    """One demonstration, step by step."""

    model_file: str
    seed: int
    actions: list = field(default_factory=list)
    states: list = field(default_factory=list)
    rewards: list = field(default_factory=list)
    obs: dict[str, list] = field(default_factory=dict)
    success: bool = False
    attrs: dict = field(default_factory=dict)  # more of the demo group's attributes (JSON text or numbers)

    def add(self, *, action, state, reward: float, obs: dict[str, np.ndarray]) -> None:
        self.actions.append(np.asarray(action, dtype=np.float64))
        if state is not None:
            self.states.append(np.asarray(state, dtype=np.float64))
        self.rewards.append(float(reward))
        for key, value in obs.items():
            self.obs.setdefault(key, []).append(value)

    def __len__(self) -> int:
        return len(self.actions)


def write(path: Path, *, backend: str, env_name: str, env_kwargs: dict, instruction: str,
          episodes: list[Episode], image_convention: str = "opengl", recorder: str | None = None) -> None:
    """`image_convention`: how the images are stored ("opengl": bottom row first, as robosuite renders them;
    "opencv": upright, as a camera delivers them). `recorder` names a writer other than our simulators'
    demonstrators (problem_info's `recorder`: worker/distill/producers.py tells its files apart by it)."""
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        described = descriptor(backend)
        if described.demo_controller is not None:  # what the recorded actions command, as robosuite declares it
            env_kwargs = {"controller_configs": described.demo_controller, **env_kwargs}
        data.attrs["env_args"] = json.dumps({"env_name": env_name, "type": described.env_type, "env_kwargs": env_kwargs})
        data.attrs["macros_image_convention"] = image_convention
        data.attrs["env"] = env_name
        problem = {"language_instruction": instruction, "backend": backend}
        data.attrs["problem_info"] = json.dumps(problem | ({"recorder": recorder} if recorder else {}))
        data.attrs["total"] = sum(len(e) for e in episodes)
        for index, episode in enumerate(episodes):
            group = data.create_group(f"demo_{index}")
            group.attrs["num_samples"] = len(episode)
            if episode.model_file:  # a real robot has no MJCF, and no simulator states to keep
                group.attrs["model_file"] = episode.model_file
            group.attrs["seed"] = episode.seed
            for key, value in episode.attrs.items():
                group.attrs[key] = value
            group.create_dataset("actions", data=np.stack(episode.actions))
            if episode.states:
                group.create_dataset("states", data=np.stack(episode.states))
            group.create_dataset("rewards", data=np.asarray(episode.rewards))
            dones = np.zeros(len(episode), dtype=np.int64)
            dones[-1] = int(episode.success)
            group.create_dataset("dones", data=dones)
            obs = group.create_group("obs")
            for key, values in episode.obs.items():
                array = np.stack(values)
                options = {"compression": "gzip", "compression_opts": 4, "chunks": (1, *array.shape[1:])} \
                    if key.endswith(("_image", "_depth")) else {}
                obs.create_dataset(key, data=array, **options)
