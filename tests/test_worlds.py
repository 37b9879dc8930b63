"""Warm worlds: a world reset to a seed is in the very state a fresh build for that seed starts in, and the
same motions take both along the same trajectory, bit for bit; a world whose model is drawn from the seed
is rebuilt. And the episode video, drawn after the result is recorded, is attached to it."""

import os

import numpy as np
import pytest

from core.blobs import BlobStore
from core.database import transaction
from sandbox import jail
from server.catalog.builtin import DEFAULT_BUDGETS
from core.models.runs import Episode, EpisodeState
from tests.conftest import episode_spec
from tests.test_worker import ORDINARY, drain, episodes, queue_run, worker  # noqa: F401  (worker: a fixture)
from worker import video
from worker.backends import make_backend
from worker.episode import EpisodeRunner
from worker.main import WorkerLoop
from worker.video_worker import VideoWorker
from worker.worlds import Worlds, world_key

CASES = [
    ("metaworld", "pick-place-v3", {}, ["corner"]),
    ("metaworld", "drawer-open-v3", {"layout": "pos"}, ["corner"]),
    ("robosuite", "Stack", {"layout": "pos"}, ["agentview"]),
]


def state(world) -> np.ndarray:
    """The simulator's state, and where every body is (a layout may move a body of the model itself)."""
    d = world.data
    return np.concatenate([[d.time], d.qpos, d.qvel, d.act, d.ctrl, d.mocap_pos.ravel(), d.mocap_quat.ravel(),
                           d.xpos.ravel()])


def trajectory(world) -> np.ndarray:
    """The states along a few motions and grips, from where the world starts."""
    states = [state(world)]
    start = world.eef()["pos"]
    for offset in ([0.03, 0.0, 0.04], [0.0, 0.02, 0.0]):
        world.move(start + np.array(offset))
        states.append(state(world))
    world.grip(0.0)
    states.append(state(world))
    return np.concatenate(states)


@pytest.mark.parametrize("backend,env_name,scene,cameras", CASES)
def test_a_warm_world_reset_to_a_seed_moves_as_a_fresh_one(backend, env_name, scene, cameras):
    fresh = make_backend(backend, env_name, 52, horizon=500, cameras=cameras, scene=scene)
    try:
        expected = trajectory(fresh)
    finally:
        fresh.close()
    worlds = Worlds()
    try:
        world, warm = worlds.take(backend, env_name, 51, horizon=500, cameras=cameras, scene=scene)
        assert not warm
        first_start = state(world)
        trajectory(world)  # another seed's episode leaves the world somewhere else
        worlds.give_back(world, world_key(backend, env_name, scene, cameras))
        again, warm = worlds.take(backend, env_name, 52, horizon=500, cameras=cameras, scene=scene)
        assert warm and again is world and again.steps == 0
        assert not np.array_equal(first_start, state(again))  # another seed, another layout
        np.testing.assert_array_equal(trajectory(again), expected)
        assert again.steps > 0
    finally:
        worlds.close()


def test_a_world_whose_model_comes_from_the_seed_is_rebuilt():
    worlds = Worlds()
    try:
        world, _ = worlds.take("robosuite", "Lift", 51, horizon=100, cameras=["agentview"], scene={})
        assert not world.resettable  # the cube's size is drawn from the seed when the model is made
        worlds.give_back(world, world_key("robosuite", "Lift", {}, ["agentview"]))
        again, warm = worlds.take("robosuite", "Lift", 52, horizon=100, cameras=["agentview"], scene={})
        assert not warm and again is not world
        again.close()
    finally:
        worlds.close()


def test_an_episode_on_a_warm_world_is_the_episode_on_a_new_one(runner, example_source):
    runner.store_video()  # settles another test's last episode: its world goes back to the pool...
    runner.worlds.close()  # ...which is emptied: the first episode builds its world
    strip = lambda result: [{k: v for k, v in t.items() if k != "ms"} for t in result.trace]  # noqa: E731
    built = runner.run(episode_spec(example_source, seed=53))
    runner.run(episode_spec(example_source, seed=52))
    reset = runner.run(episode_spec(example_source, seed=53))
    assert (built.environment["world"], reset.environment["world"]) == ("built", "reset")
    assert strip(built) == strip(reset) and (built.steps, built.success) == (reset.steps, reset.success)


def test_the_worker_attaches_the_video_after_recording_the_result(settings, sessions, runner):
    loop = WorkerLoop(settings, name="video-worker")
    media = BlobStore(settings.data_dir)
    loop.runner = EpisodeRunner(runner.zygote, media=media)  # the session's zygote (closed with the session)
    try:
        run_id = queue_run(sessions, "def run(api):\n    api.move(api.eef()['pos'])\n    api.grip(0.0)\n", [51])
        assert drain(loop) == 1
        (episode,) = episodes(sessions, run_id)
        assert episode.state == EpisodeState.DONE and episode.video is None  # the result first, the video after
        loop.attach_videos(loop.videos.finished(wait=True, timeout=60))
    finally:
        loop.runner.worlds.close()
        loop.videos.close()
    (episode,) = episodes(sessions, run_id)
    assert episode.video
    assert media.path(video.VIDEOS, episode.video, video.VIDEO_SUFFIX).stat().st_size > 0
    assert episode.timing["video"] < 0.05  # on the episode's path: state copies only, no drawing


def test_the_video_process_draws_what_the_worker_would_draw(tmp_path):
    """Byte for byte (the encoder is deterministic), for two seeds' episodes on one warm world: the second
    travels as changed model fields only, over the model the first one sent."""
    store = BlobStore(tmp_path)
    videos = VideoWorker(tmp_path)
    worlds = Worlds()
    key = world_key("metaworld", "drawer-open-v3", {}, ["corner"])
    expected = []
    try:
        for seed in (51, 52):
            world, _ = worlds.take("metaworld", "drawer-open-v3", seed, horizon=500, cameras=["corner"], scene={})
            recorder = video.Recorder(world)
            trajectory(world)
            recorder.finish()
            expected.append(recorder.store_video(store))
            videos.submit(seed, world.model, recorder.recording())
            worlds.give_back(world, key)
        drawn = {seed: sha256 for seed, sha256, _ in videos.finished(wait=True, timeout=60)}
        assert os.sched_getscheduler(videos._process.pid) == os.SCHED_IDLE  # below the workers' niceness 19
    finally:
        videos.close()
        worlds.close()
    assert set(drawn) == {51, 52} and all(drawn.values())
    mine = [decoded(store, sha256) for sha256 in expected]
    theirs = [decoded(store, drawn[seed]) for seed in (51, 52)]
    assert len(mine[0]) > 2 and not np.array_equal(mine[0][0], mine[1][0])  # two layouts, two start frames
    for ours, its in zip(mine, theirs):  # the container's header differs (a date, an id), the frames may not
        assert len(ours) == len(its) and all(np.array_equal(a, b) for a, b in zip(ours, its))


def decoded(store: BlobStore, sha256: str) -> list[np.ndarray]:
    import cv2

    capture = cv2.VideoCapture(str(store.path(video.VIDEOS, sha256, video.VIDEO_SUFFIX)))
    frames = []
    while (frame := capture.read())[0]:
        frames.append(frame[1])
    return frames


def test_the_next_episodes_jailed_child_is_forked_between_episodes(worker, sessions):
    run_id = queue_run(sessions, ORDINARY, [51, 52, 53])
    assert drain(worker) == 3
    assert [(e.exit_reason, e.output) for e in episodes(sessions, run_id)] == [("returned", "0.09\n")] * 3
    limits, spare = worker.runner._spare  # waiting in its jail for the next episode's program, under its limits
    assert spare.returncode is None and limits == jail.Limits(cpu_seconds=int(DEFAULT_BUDGETS["wall_seconds"]) + 5)
    other = queue_run(sessions, ORDINARY, [54])
    with transaction(sessions) as session:  # an episode with other limits forks a child of its own
        cell = session.get(Episode, episodes(sessions, other)[0].id).run.cell
        cell.budgets = {**cell.budgets, "memory_mib": 1024}
    assert drain(worker) == 1 and episodes(sessions, other)[0].output == "0.09\n"
    assert spare.returncode is not None  # let go of, not leaked
