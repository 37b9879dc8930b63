"""Episodes through the real channel against a real Meta-World scene: outcomes are classified."""

import textwrap

import pytest

from tests.conftest import episode_spec
from worker.episode import EpisodeSpec, IntegrityError


@pytest.fixture
def episode(runner):
    def run(source: str, seed: int = 51, **budgets):
        return runner.run(episode_spec(textwrap.dedent(source), seed, **budgets))

    return run


def test_a_program_that_returns(episode):
    result = episode("""
        def run(api):
            print("position", [round(float(v), 3) for v in api.eef()["pos"]])
            api.log("hello", 42)
    """)
    assert result.exit_reason == "returned" and result.success is False and result.error is None
    assert result.output.startswith("position [")
    assert [t["call"] for t in result.trace] == ["eef", "log"]
    assert result.trace[1]["args"] == {"message": "hello 42"}
    assert result.calls["by_call"] == {"eef": 1, "log": 1}
    assert result.environment["versions"]["mujoco"] == "3.3.0"
    assert {"seccomp", "landlock", "rlimits"} <= set(result.environment["jail"])


def test_the_error_is_the_programs_own_traceback(episode):
    result = episode("""
        def helper():
            return {}["missing"]

        def run(api):
            api.eef()
            helper()
    """)
    assert result.exit_reason == "raised"
    assert 'File "policy.py", line 7, in run' in result.error
    assert 'File "policy.py", line 3, in helper' in result.error
    assert "KeyError: 'missing'" in result.error
    assert "sandbox" not in result.error and "worker" not in result.error


def test_refused_calls_raise_api_error_in_the_program(episode):
    result = episode("""
        def run(api):
            try:
                api.capture("no-such-camera")
            except Exception as exc:
                print(type(exc).__name__, exc)
            api.move([0, 0.6, 0.2], R=[[0, 1, 0], [1, 0, 0], [0, 0, 1]])
    """)
    assert "ApiError unknown camera 'no-such-camera'" in result.output
    assert result.exit_reason == "raised" and "wrist is fixed" in result.error


def test_spending_a_budget_ends_the_episode(episode):
    result = episode("""
        def run(api):
            while True:
                api.grip(0.05)
    """, motion=3)
    assert result.exit_reason == "budget:motion"
    assert result.calls["by_family"]["motion"] == 3
    assert result.trace[-1]["error"] == "motion budget of 3 spent"


def test_the_horizon_ends_the_episode(episode):
    result = episode("""
        def run(api):
            for i in range(1000):
                api.move([0.0, 0.6, 0.1 + 0.1 * (i % 2)])
    """)
    assert result.exit_reason == "horizon" and result.steps == 500
    assert result.sim_time == pytest.approx(500 * 0.0125)


def test_the_wall_clock_kills_a_busy_program(episode):
    result = episode("""
        def run(api):
            while True:
                pass
    """, wall_seconds=1)
    assert result.exit_reason == "wall_clock"


def test_a_crashing_interpreter_is_classified(episode):
    result = episode("""
        import numpy as np
        def run(api):
            np.lib.stride_tricks.as_strided(np.zeros(1), shape=(1 << 40,), strides=(1 << 12,)).sum()
    """)
    assert result.exit_reason == "crashed" and "SIGSEGV" in result.error


def test_garbage_on_the_channel_is_a_protocol_error(episode):
    result = episode("""
        import numpy as np
        def run(api):
            np.lib.npyio.os.write(api._channel._up, b"\\x00\\x00\\x00\\x07garbage")
            api.eef()
    """)
    assert result.exit_reason == "protocol_error"


def test_huge_output_is_truncated_not_stored(episode):
    result = episode("""
        def run(api):
            for _ in range(20000):
                print("x" * 100)
    """)
    assert result.exit_reason == "returned"
    assert len(result.output) < 70_000 and "output truncated" in result.output


def test_a_tampered_source_never_runs(runner):
    spec = EpisodeSpec(backend="metaworld", env_name="pick-place-v3", seed=51, horizon=500, cameras=["corner"],
                       source="def run(api): pass\n", sha256="0" * 64)
    with pytest.raises(IntegrityError):
        runner.run(spec)


def test_same_program_and_seed_give_the_same_trajectory(episode, example_source):
    first, second = episode(example_source, seed=52), episode(example_source, seed=52)
    strip = lambda trace: [{k: v for k, v in t.items() if k != "ms"} for t in trace]  # noqa: E731
    assert strip(first.trace) == strip(second.trace)
    assert (first.success, first.steps) == (second.success, second.steps) == (True, first.steps)
    other = episode(example_source, seed=53)
    assert strip(other.trace) != strip(first.trace)
