"""Fidelity of the policy API: Meta-World's own expert policies run two ways on the same seeds.

1. directly, on the environment built exactly as the backend builds it: `obs = reset()`, then
   `env.step(policy.get_action(obs))` for up to 500 steps, success latched on `info["success"]`;
2. wrapped as a policy program that sees only the API, through a real `EpisodeRunner` (the jailed
   path). The program carries the expert's own source (its class, verbatim, with its `Policy` base
   and metaworld imports stripped, after small stand-ins for `move`, `Action` and
   `assert_fully_parsed`) and rebuilds, every step, the 39-number observation the expert reads:
   the hand body from `eef()` (the tool point between the pads) + `tool_rotation()` + `gripper()`,
   the jaw opening from `gripper()`, and each object from `capture()` + `sam3()` masks
   back-projected with the frame's depth, K and T_base_cam; then `act()`s the expert's action.

Fixed geometric offsets (hand body from tool point, claw from pad width, each object's observed
point from features of its visible surface) are calibrated here against the simulator on seeds
1000-1009, never on the measured seeds. The table gives, per task, both success rates, their
difference in points, the median wall time of a wrapped episode, and in how many episodes the
wrapped run took exactly as many steps as the direct one.

    .venv/bin/python bench/fidelity.py [--seeds 15] [--tasks pick-place,door-open]
"""

from __future__ import annotations

import argparse
import hashlib
import inspect
import os
import pprint
import re
import statistics
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import worker  # noqa: E402,F401  (sets MUJOCO_GL before mujoco is imported)
import numpy as np  # noqa: E402
from metaworld.env_dict import ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE  # noqa: E402
from metaworld.policies import ENV_POLICY_MAP  # noqa: E402
from metaworld.policies.action import Action  # noqa: E402

from server.catalog import builtin  # noqa: E402
from worker.backends.metaworld import MetaWorldBackend  # noqa: E402
from worker.episode import EpisodeRunner, EpisodeSpec  # noqa: E402
from worker.perception import OraclePerception  # noqa: E402

MEASURED_SEEDS = 51  # first seed measured; --seeds N takes N from here
CALIBRATION_SEEDS = range(1000, 1010)
CALIBRATION_EVERY = 6  # objects are calibrated on every sixth step of the expert's own trajectory
HORIZON = 500
AGREEMENT_POINTS = 10.0
BUDGETS = {"capture": 1000, "perception": 3000, "motion": 1000, "sense": 10_000, "log": 1000, "wall_seconds": 120}

# ---------------------------------------------------------------------------------------------
# How each expert's objects are seen. Each estimator fills one 3-slot of the observation (4 = the
# first object, 11 = the second, 36 = the goal) from the points of one sam3 mask: per axis, one
# statistic of the visible surface plus a calibrated offset. Views are tried in order; a view whose
# mask has fewer than MIN_POINTS points is skipped. Static objects are seen once, at the start.
# ---------------------------------------------------------------------------------------------
TASK_SETUP = {
    "pick-place": {
        # puck_pos is the puck's centre: its +x edge less the radius, the middle of its y extent,
        # its top less the half-height; goal_pos the marker sphere's centre, from its visible cap
        "objects": {"puck": ["geom:objGeom"], "goal marker": ["site:goal"]},
        "estimators": [
            {"slot": 4, "phrase": "puck", "static": False,
             "views": [("corner4", ("max", "mid", "p90")), ("corner3", ("max", "mid", "p90"))]},
            {"slot": 36, "phrase": "goal marker", "static": True,
             "views": [("corner4", ("max", "min", "max")), ("corner3", ("max", "min", "max"))]},
        ],
    },
    "drawer-open": {
        # drwr_pos is the handle: it only slides along y, so its x and z come from the handle's
        # extremes and its y from the handle's front face (nearest the robot)
        "objects": {"drawer handle": ["geom:objGeom"]},
        "estimators": [
            {"slot": 4, "phrase": "drawer handle", "static": False,
             "views": [("corner3", ("max", "min", "max")), ("corner4", ("max", "min", "max"))]},
        ],
    },
    "drawer-close": {
        "objects": {"drawer handle": ["geom:objGeom"]},
        "estimators": [
            {"slot": 4, "phrase": "drawer handle", "static": False,
             "views": [("corner3", ("max", "min", "max")), ("corner", ("min", "min", "max"))]},
        ],
    },
    "door-open": {
        # door_pos is the handle geom's origin: the mean x, median y and top of the handle's visible
        # surface; the handle swings with the door, which shifts these by a few mm (p95 ~4.5 mm)
        "objects": {"door handle": ["geom:handle"]},
        "estimators": [
            {"slot": 4, "phrase": "door handle", "static": False,
             "views": [("corner", ("mean", "median", "max")), ("corner4", ("mean", "median", "max"))]},
        ],
    },
    "button-press-topdown": {
        # button_pos is the top of the button: the cap's +x and -y edges less its radius, and the
        # median height of its visible surface (within 1 mm of the top)
        "objects": {"button": ["geom:btnGeom"]},
        "estimators": [
            {"slot": 4, "phrase": "button", "static": False,
             "views": [("corner3", ("max", "min", "median")), ("corner4", ("max", "min", "p90"))]},
        ],
    },
    "assembly": {
        # wrench_pos is a site on the ring's handle (from the handle's upper percentiles); peg_pos
        # (the goal) the centre of the peg's top, from its front edge and its highest point
        "objects": {"ring handle": ["geom:WrenchHandle"], "peg": ["body:peg"]},
        "estimators": [
            {"slot": 4, "phrase": "ring handle", "static": False,
             "views": [("corner4", ("p90", "p10", "p90")), ("corner3", ("p90", "p10", "p90"))]},
            {"slot": 36, "phrase": "peg", "static": True,
             "views": [("corner", ("p10", "min", "max")), ("topview", ("mean", "min", "max"))]},
        ],
    },
    "peg-insert-side": {
        # peg_pos is the grasp site on the peg, from its +x end, near side and top; the expert reads
        # only the goal's y, and the hole's marker (a few pixels) is the only part of the box that
        # the oracle can name (the box's bodies and geoms have no names)
        "objects": {"peg": ["geom:peg"], "hole": ["site:hole"]},
        "estimators": [
            {"slot": 4, "phrase": "peg", "static": False,
             "views": [("corner4", ("max", "p10", "max")), ("corner3", ("max", "p10", "max"))]},
            {"slot": 36, "phrase": "hole", "static": True, "min_points": 1,
             "views": [("topview", ("mean", "mean", "mean")), ("behindGripper", ("mean", "mean", "mean"))]},
        ],
    },
}
MIN_POINTS = 20


# ---------------------------------------------------------------------------------------------
# The program's own functions (numpy only). They are copied into the program with
# inspect.getsource, and the calibration below calls the very same functions.
# ---------------------------------------------------------------------------------------------
def surface_points(frame, mask):
    """The 3-D points (robot base frame) of a mask's pixels that have depth."""
    rows, cols = np.nonzero(mask)
    z = frame["depth"][rows, cols].astype(np.float64)
    keep = (z > 0) & (z < 10.0)
    rows, cols, z = rows[keep], cols[keep], z[keep]
    K, T = frame["K"], frame["T_base_cam"]
    cam = np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z, np.ones_like(z)], axis=1)
    return (cam @ np.asarray(T).T)[:, :3]


def surface_features(points, names):
    """Per axis, the named statistic of the points' coordinate."""
    out = np.zeros(3)
    for axis in range(3):
        column, name = points[:, axis], names[axis]
        if name == "mean":
            out[axis] = column.mean()
        elif name == "median":
            out[axis] = np.median(column)
        elif name == "min":
            out[axis] = column.min()
        elif name == "max":
            out[axis] = column.max()
        elif name == "mid":
            out[axis] = (column.min() + column.max()) / 2
        elif name == "p10":
            out[axis] = np.percentile(column, 10)
        elif name == "p90":
            out[axis] = np.percentile(column, 90)
        else:
            raise ValueError(f"unknown feature {name}")
    return out


def mask_of(found, phrase):
    """The mask sam3 returned under exactly this phrase (a shorter phrase also matches longer ones)."""
    for item in found:
        if item["label"] == phrase:
            return item["mask"]
    return None


def hand_position(tool, rotation, width, effort, grip_command, hand_model):
    """The hand body: the tool point plus an offset in the hand's frame. The tool point is the middle
    of the two finger pads, which slide unequally; while the jaw squeezes (0 < effort < 1) the right
    finger's servo tells where that finger is (its command less its effort), else the width must do."""
    squeezing = 0.0 < effort < 1.0
    terms = np.array([1.0, width, grip_command - effort if squeezing else 0.0])
    local = np.asarray(hand_model["squeezing" if squeezing else "free"]) @ terms
    return np.asarray(tool) + np.asarray(rotation) @ local


# ---------------------------------------------------------------------------------------------
# The program: stand-ins, the expert verbatim, the observation builder, run(api).
# ---------------------------------------------------------------------------------------------
STAND_INS = '''
def move(from_xyz, to_xyz, p):
    """metaworld.policies.policy.move, without its warning."""
    error = to_xyz - from_xyz
    response = p * error
    return response


def assert_fully_parsed(func):
    """metaworld.policies.policy.assert_fully_parsed."""
    def inner(obs):
        obs_dict = func(obs)
        assert len(obs) == sum(
            [len(i) if isinstance(i, np.ndarray) else 1 for i in obs_dict.values()]
        ), "Observation not fully parsed"
        return obs_dict

    return inner
'''

RUN = '''
def observe(api, estimates, grip_command):
    """The 39-number Meta-World observation, from API calls only."""
    frames = {}
    for spec in ESTIMATORS:
        if spec["static"] and spec["slot"] in estimates:
            continue
        for cam, names, offset in spec["views"]:
            if cam not in frames:
                frames[cam] = api.capture(cam)
            mask = mask_of(api.sam3(spec["phrase"], cam), spec["phrase"])
            if mask is None:
                continue
            points = surface_points(frames[cam], mask)
            if len(points) < spec["min_points"]:
                continue
            estimates[spec["slot"]] = surface_features(points, names) + np.array(offset)
            break
    tool = np.asarray(api.eef()["pos"], dtype=np.float64)
    rotation = np.asarray(api.tool_rotation(), dtype=np.float64)
    jaw = api.gripper()
    width, effort = float(jaw["width"]), float(jaw["effort"])
    obs = np.zeros(39)
    hand = hand_position(tool, rotation, width, effort, grip_command, HAND_MODEL)
    obs[0:3] = np.clip(hand, HAND_LOW, HAND_HIGH)
    obs[3] = np.clip((width + CLAW_MINUS_PAD_M) / 0.1, 0.0, 1.0)
    for slot, value in estimates.items():
        obs[slot:slot + 3] = value
    return obs  # quaternions and the previous frame stay zero: no expert here reads them


def run(api):
    policy = EXPERT()
    estimates = {}
    grip_command = -1.0  # the jaw starts open
    while True:  # until the episode ends: success, the horizon, or a budget
        obs = observe(api, estimates, grip_command)
        action = [float(a) for a in policy.get_action(obs)]
        api.act(action)
        grip_command = min(max(action[3], -1.0), 1.0)
'''

def program_source(task: str, calibration: dict) -> str:
    env_name = f"{task}-v3"
    expert = ENV_POLICY_MAP[env_name]
    expert_source = inspect.getsource(expert)
    expert_source = re.sub(rf"^class {expert.__name__}\(Policy\):", f"class {expert.__name__}:", expert_source,
                           flags=re.M)
    assert "metaworld" not in expert_source and "(Policy)" not in expert_source
    estimators = []
    for spec in TASK_SETUP[task]["estimators"]:
        views = [(cam, list(names), [round(float(v), 6) for v in calibration["offsets"][(spec["slot"], cam)]])
                 for cam, names in spec["views"]]
        estimators.append({"slot": spec["slot"], "phrase": spec["phrase"], "static": spec["static"],
                           "min_points": spec.get("min_points", MIN_POINTS), "views": views})
    helpers = "\n\n".join(inspect.getsource(f) for f in (surface_points, surface_features, mask_of, hand_position))
    constants = "\n".join([
        f"ESTIMATORS = {pprint.pformat(estimators, width=110, sort_dicts=False)}",
        "HAND_MODEL = " + repr({k: np.round(v, 6).tolist() for k, v in calibration["hand_model"].items()}),
        f"CLAW_MINUS_PAD_M = {calibration['claw_minus_pad']:.6f}",
        f"HAND_LOW = np.array({[float(v) for v in calibration['hand_low']]})",
        f"HAND_HIGH = np.array({[float(v) for v in calibration['hand_high']]})",
    ])
    parts = [
        f'"""Meta-World\'s own expert for {env_name}, seeing the world only through the API (bench/fidelity.py)."""',
        "from __future__ import annotations",
        "from typing import Any\n\nimport numpy as np",
        "PROVENANCE = " + repr({
            "expert": f"metaworld {expert.__module__}.{expert.__name__}, verbatim",
            "offsets": "calibrated against the simulator on seeds "
                       f"{CALIBRATION_SEEDS.start}-{CALIBRATION_SEEDS.stop - 1}",
        }),
        constants,
        STAND_INS.strip(),
        inspect.getsource(Action).strip(),
        expert_source.strip(),
        f"EXPERT = {expert.__name__}",
        helpers.strip(),
        RUN.strip(),
    ]
    return "\n\n\n".join(parts) + "\n"


# ---------------------------------------------------------------------------------------------
# Calibration: the expert on the true observation, through the backend's own sensing.
# ---------------------------------------------------------------------------------------------
def calibrate(task: str) -> dict:
    setup = TASK_SETUP[task]
    env_name = f"{task}-v3"
    perception = OraclePerception(setup["objects"])
    samples: dict = {}
    hand_rows, claw_rows = [], []
    for seed in CALIBRATION_SEEDS:
        backend = MetaWorldBackend(env_name, seed, horizon=HORIZON, cameras=builtin.METAWORLD_CAMERAS, scene={})
        env = backend.env
        obs = _reset_obs(backend)
        policy = ENV_POLICY_MAP[env_name]()
        grip_command = -1.0
        for step in range(HORIZON):
            tool = backend.eef()["pos"]
            rotation = backend.tool_rotation()
            jaw = backend.gripper()
            width, effort = jaw["width"], jaw["effort"]
            hand_rows.append((rotation.T @ (obs[0:3] - tool), width, effort, grip_command))
            if obs[3] < 0.999:
                claw_rows.append(obs[3] * 0.1 - width)
            # what each view sees: a moving object's first view every CALIBRATION_EVERY steps, its
            # fallbacks half as often; a static object's views at the start, where the program looks
            wanted = []
            for spec in setup["estimators"]:
                for index, (cam, names) in enumerate(spec["views"]):
                    every = CALIBRATION_EVERY * (1 if index == 0 else 2)
                    if (step == 0) if spec["static"] else (step % every == 0):
                        wanted.append((spec, cam, names))
            frames = {cam: backend.capture(cam) for cam in sorted({cam for _, cam, _ in wanted})}
            for spec, cam, names in wanted:
                mask = mask_of(perception.masks(frames[cam], spec["phrase"]), spec["phrase"])
                if mask is None:
                    continue
                points = surface_points(frames[cam], mask)
                if len(points) >= spec.get("min_points", MIN_POINTS):
                    truth = obs[spec["slot"]:spec["slot"] + 3]
                    samples.setdefault((spec["slot"], cam), []).append(truth - surface_features(points, names))
            action = policy.get_action(obs)
            grip_command = float(np.clip(action[3], -1.0, 1.0))
            obs, _reward, _terminated, _truncated, info = env.step(action)
            if info["success"]:
                break
        backend.close()
    hand_model, hand_error = _fit_hand(hand_rows)
    offsets, spread = {}, {}
    for key, rows in samples.items():
        rows = np.array(rows)
        offsets[key] = np.median(rows, axis=0)
        spread[key] = (len(rows), float(np.percentile(np.abs(rows - offsets[key]), 95, axis=0).max()))
    env = ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE[f"{env_name}-goal-observable"](seed=CALIBRATION_SEEDS.start)
    space = env.sawyer_observation_space
    env.close()
    # the observation's jaw opening is the claw bodies' distance, a fixed amount more than the pads';
    # a jaw that never closes (clipped at 1) bounds it from below
    claw = float(np.median(claw_rows)) if claw_rows else float(0.1 - min(row[1] for row in hand_rows))
    return {"hand_model": hand_model, "hand_error": hand_error,
            "claw_minus_pad": claw, "offsets": offsets, "spread": spread,
            "hand_low": space.low[0:3], "hand_high": space.high[0:3]}


def _fit_hand(rows: list) -> tuple[dict, float]:
    """Least squares of the hand's offset from the tool point (hand frame) on [1, width, command - effort]
    while the jaw squeezes, on [1, width] otherwise (just [1] where the width never changes)."""
    offsets = np.array([row[0] for row in rows])
    width, effort, command = (np.array([row[k] for row in rows]) for k in (1, 2, 3))
    squeezing = (effort > 0.0) & (effort < 1.0)
    model, worst = {}, 0.0
    for name, where, finger in (("free", ~squeezing, False), ("squeezing", squeezing, True)):
        if where.sum() < 10:  # a jaw that never squeezes (or always does): one model for both
            if name == "squeezing":
                model[name] = model["free"]
                continue
            where, finger = np.ones_like(squeezing), False
        w = width[where] if np.ptp(width[where]) > 0.005 else np.zeros(where.sum())
        design = np.stack([np.ones_like(w), w, command[where] - effort[where] if finger else np.zeros_like(w)], axis=1)
        coefficients = np.linalg.lstsq(design, offsets[where], rcond=None)[0].T  # 3 axes x 3 terms
        model[name] = coefficients
        worst = max(worst, float(np.abs(offsets[where] - design @ coefficients.T).max()))
    return model, worst


def _reset_obs(backend: MetaWorldBackend) -> np.ndarray:
    """The observation reset() returned (the backend has reset the env; this rebuilds the same vector)."""
    env = backend.env
    current = env._get_curr_obs_combined_no_goal()
    obs = np.hstack((current, current, env._get_pos_goal()))
    return np.clip(obs, env.sawyer_observation_space.low, env.sawyer_observation_space.high)


# ---------------------------------------------------------------------------------------------
# The two ways of running the expert.
# ---------------------------------------------------------------------------------------------
def run_direct(task: str, seed: int) -> tuple[bool, int, float]:
    env_name = f"{task}-v3"
    started = time.monotonic()
    env = ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE[f"{env_name}-goal-observable"](seed=seed)
    obs, _info = env.reset()
    policy = ENV_POLICY_MAP[env_name]()
    success, steps = False, 0
    for steps in range(1, HORIZON + 1):
        obs, _reward, _terminated, truncated, info = env.step(policy.get_action(obs))
        if info["success"]:
            success = True
            break
        if truncated:
            break
    env.close()
    return success, steps, time.monotonic() - started


def wrapped_spec(task: str, seed: int, source: str) -> EpisodeSpec:
    return EpisodeSpec(backend="metaworld", env_name=f"{task}-v3", seed=seed, horizon=HORIZON,
                       cameras=list(builtin.METAWORLD_CAMERAS), source=source,
                       sha256=hashlib.sha256(source.encode()).hexdigest(), budgets=dict(BUDGETS), scene={},
                       objects=TASK_SETUP[task]["objects"])


def prepare(task: str, seeds: list[int]) -> tuple[dict, list]:
    """What the wrapped runs of a task need first: its calibration, and the direct runs to compare with."""
    warnings.filterwarnings("ignore")
    started = time.monotonic()
    calibration = calibrate(task)
    calibration["seconds"] = time.monotonic() - started
    return calibration, [run_direct(task, seed) for seed in seeds]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=15, help="how many seeds from 51 (default 15)")
    parser.add_argument("--tasks", help="comma-separated tasks (default: the catalog's Meta-World tasks)")
    parser.add_argument("--save-programs", metavar="DIR", help="write each generated program there")
    parser.add_argument("-v", "--verbose", action="store_true", help="print the calibration and each episode")
    args = parser.parse_args()
    catalog = [t.env_name.removesuffix("-v3") for t in builtin.TASKS if t.suite_id == "metaworld"]
    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()] if args.tasks else catalog
    unknown = [t for t in tasks if t not in catalog]
    unseen = [t for t in tasks if t not in TASK_SETUP]
    if unknown:
        parser.error(f"unknown tasks {unknown}; the catalog's Meta-World tasks are {catalog}")
    if unseen:
        parser.error(f"no estimators for {unseen} in TASK_SETUP")
    if args.seeds < 1:
        parser.error("--seeds must be at least 1")
    seeds = list(range(MEASURED_SEEDS, MEASURED_SEEDS + args.seeds))
    warnings.filterwarnings("ignore")

    started = time.monotonic()
    rows = []
    print(HEADER, flush=True)
    runner = EpisodeRunner()  # one runner, one zygote, for every wrapped episode
    try:
        runner.profile  # the zygote starts here, not inside the first episode
        for task in tasks:
            # one task at a time, so that a wrapped episode's wall time is its own (the renderer is
            # multi-threaded, and this machine has few cores)
            calibration, direct = prepare(task, seeds)
            source = program_source(task, calibration)
            if args.save_programs:
                os.makedirs(args.save_programs, exist_ok=True)
                Path(args.save_programs, f"{task}.py").write_text(source)
            wrapped = [runner.run(wrapped_spec(task, seed, source)) for seed in seeds]
            rows.append((task, direct, wrapped))
            if args.verbose:
                _explain(task, calibration, seeds, direct, wrapped)
            print(_row(task, direct, wrapped), flush=True)
    finally:
        runner.close()
        _release_render_contexts()

    print()
    print(HEADER)
    agree = True
    for task, direct, wrapped in rows:
        print(_row(task, direct, wrapped))
        agree &= abs(_rate([r.success for r in wrapped]) - _rate([d[0] for d in direct])) <= AGREEMENT_POINTS
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"\n{len(seeds)} seeds per task ({seeds[0]}-{seeds[-1]}), {time.monotonic() - started:.0f} s in all "
          f"on {os.cpu_count()} cores (load average now {load})")
    print(f"every task agrees within {AGREEMENT_POINTS:.0f} points: {'yes' if agree else 'NO'}")


def _explain(task, calibration, seeds, direct, wrapped) -> None:
    model = {k: np.round(v, 4).tolist() for k, v in calibration["hand_model"].items()}
    print(f"# {task}: calibrated in {calibration['seconds']:.1f} s; hand offset (hand frame) on "
          f"[1, width, command - effort]: {model}, max error {calibration['hand_error'] * 1000:.1f} mm; "
          f"claw - pad {calibration['claw_minus_pad'] * 1000:.2f} mm")
    for (slot, cam), (count, p95) in calibration["spread"].items():
        offset = np.round(calibration["offsets"][(slot, cam)], 4).tolist()
        print(f"#   obs[{slot}:{slot + 3}] from {cam:<14} offset {offset}, "
              f"p95 error {p95 * 1000:.1f} mm over {count} frames")
    for seed, d, w in zip(seeds, direct, wrapped):
        print(f"#   seed {seed}: direct {'ok' if d[0] else '--'} {d[1]:>3} steps | wrapped "
              f"{'ok' if w.success else '--'} {w.steps:>3} steps, {w.exit_reason}, {w.wall_time:.1f} s"
              + (f" | {w.error.strip().splitlines()[-1]}" if w.error else ""))


def _release_render_contexts() -> None:
    """Free the GL contexts the renderer keeps for reuse, before EGL is torn down at exit (which
    otherwise prints an EGLError per context)."""
    from worker.backends import render

    cache = getattr(getattr(render, "_contexts", None), "_cache", None)
    while cache:
        _key, (gl, mjr) = cache.popitem()
        mjr.free()
        gl.free()


HEADER = (f"{'task':<22} {'direct':>7} {'wrapped':>8} {'diff pts':>8}  {'median wrapped wall s':>21}"
          f"  {'same steps':>10}")


def _rate(successes: list[bool]) -> float:
    return 100.0 * sum(successes) / len(successes)


def _row(task, direct, wrapped) -> str:
    d, w = _rate([r[0] for r in direct]), _rate([r.success for r in wrapped])
    wall = statistics.median(r.wall_time for r in wrapped)
    same = sum(r.steps == steps for r, (_ok, steps, _s) in zip(wrapped, direct))
    return (f"{task:<22} {d:>6.0f}% {w:>7.0f}% {w - d:>+8.0f}  {wall:>21.2f}"
            f"  {same:>5}/{len(direct):<4}")


if __name__ == "__main__":
    main()
