"""Meta-World's own expert policies as demonstrators, recorded from the backend's simulator."""

from __future__ import annotations

import numpy as np
from metaworld.policies import ENV_POLICY_MAP

from worker.backends.base import EpisodeEnded
from worker.backends.cameras import CameraRig
from worker.backends.metaworld import MetaWorldBackend
from worker.demos.hdf5 import Episode

SETTLE_STEPS = 5  # recorded after success, so that the end state is in the demonstration


def flat_state(model, data) -> np.ndarray:
    return np.concatenate([[data.time], data.qpos, data.qvel])


def observe(backend: MetaWorldBackend, rig: CameraRig, cameras: list[str]) -> dict[str, np.ndarray]:
    obs = backend.robot_observation()
    for cam in cameras:
        obs[f"{cam}_image"] = np.flipud(rig.rgb(cam))  # row 0 at the bottom, as robosuite stores images
    return obs


def demonstrate(env_name: str, seed: int, *, cameras: list[str], image_size: int = 128, max_steps: int = 500,
                scene: dict | None = None) -> Episode:
    backend = MetaWorldBackend(env_name, seed, horizon=max_steps, cameras=cameras, scene=scene or {})
    backend.stop_on_success = True
    policy = ENV_POLICY_MAP[env_name]()
    rig = CameraRig(backend.model, backend.data, base_body="base", size=image_size)
    with open(backend.env.model_name) as xml:
        episode = Episode(model_file=xml.read(), seed=seed)
    obs = backend.env._last_stable_obs if backend.env._last_stable_obs is not None else backend.env._get_obs()
    settle = None
    try:
        while settle is None or settle > 0:
            action = np.clip(policy.get_action(obs), -1, 1)
            record = observe(backend, rig, cameras)
            state = flat_state(backend.model, backend.data)
            try:
                backend.act(action.tolist())
            except EpisodeEnded as ended:
                if ended.reason != "success":
                    raise
            obs = backend.env._last_stable_obs
            episode.add(action=action, state=state, reward=float(backend.succeeded), obs=record)
            if backend.succeeded:
                episode.success = True
                settle = SETTLE_STEPS if settle is None else settle - 1
    except EpisodeEnded:  # the horizon: an unsuccessful demonstration
        pass
    finally:
        rig.close()
        backend.close()
    return episode
