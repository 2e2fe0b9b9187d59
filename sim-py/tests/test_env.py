"""The Python package of the simulator, against its promises and against the Rust binaries.

The cross-checks run the workspace's `actor` binary: set LSA_ACTOR to its path, or build it
first (`cargo build --release -p actor`), which puts it in target/release/.
"""

import json
import math
import os
import subprocess
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lsa_sim

REPO = Path(__file__).resolve().parents[2]
STACK = (16, 42, 42)


def actor_binary() -> Path:
    path = Path(os.environ.get("LSA_ACTOR", REPO / "target" / "release" / "actor"))
    if not path.exists():
        pytest.fail(f"no actor binary at {path}: run `cargo build --release -p actor` first")
    return path


def random_actions(rng, n):
    return rng.integers(0, 3, size=n)


def test_shapes_dtypes_and_spaces():
    env = lsa_sim.make("studio-2n2h", num_envs=5, seed=3)
    obs, info = env.reset()
    assert obs["obs"].shape == (5, *STACK) and obs["obs"].dtype == np.uint8
    assert obs["instruction"].shape == (5,) and obs["instruction"].dtype == np.int64
    assert list(info["env_id"]) == [0, 1, 2, 3, 4]
    obs, reward, terminated, truncated, info = env.step(np.full(5, 2))
    assert obs["obs"].shape == (5, *STACK)
    assert reward.dtype == np.float32 and reward.shape == (5,)
    assert terminated.dtype == np.bool_ and truncated.dtype == np.bool_
    assert info["success"].dtype == np.bool_
    assert info["target"].dtype == np.int64 and info["elapsed_step"].dtype == np.int64
    assert env.single_action_space == gymnasium.spaces.Discrete(3)
    for i in range(5):
        single = {"obs": obs["obs"][i], "instruction": obs["instruction"][i]}
        assert env.single_observation_space.contains(single)
    assert env.observation_space.contains(obs)
    assert env.target_names == ["Card", "Armor", "Skull", "Bonus"]
    assert env.target_difficulties == ["normal", "normal", "hard", "hard"]
    assert env.max_steps == 20
    assert lsa_sim.maps() == [
        "studio", "studio-2n2h", "maze-2n2h", "studio-6n", "studio-3n3h", "studio-8n", "tiny-2n"
    ]


def test_a_reset_repeats_the_first_frame_four_times_and_auto_reset_starts_the_next_episode():
    env = lsa_sim.make("studio", num_envs=4, seed=1)
    obs, _ = env.reset()
    frames = obs["obs"].reshape(4, 4, 4, 42, 42)
    assert all((frames[:, k] == frames[:, 0]).all() for k in range(4))
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(300):
        obs, reward, terminated, truncated, info = env.step(random_actions(rng, 4))
        assert not (terminated & truncated).any()
        for i in np.flatnonzero(terminated | truncated):
            ended += 1
            # The returned observation is the new episode's first: one frame, four times.
            frames = obs["obs"][i].reshape(4, 4, 42, 42)
            assert all((frames[k] == frames[0]).all() for k in range(4))
            if truncated[i]:
                assert info["elapsed_step"][i] == 25
                assert reward[i] == pytest.approx(-0.11)
            if info["success"][i]:
                # +10 for the target, -0.01 for the step (SPEC section 3).
                assert terminated[i] and reward[i] == pytest.approx(9.99)
        going = ~(terminated | truncated)
        assert (obs["instruction"][going] == info["target"][going]).all()
    assert ended > 30


def test_steps_are_deterministic_per_seed_and_env_whatever_the_threads():
    def play(threads, seed=7):
        env = lsa_sim.make("maze-2n2h", num_envs=6, seed=seed, num_threads=threads)
        rng = np.random.default_rng(5)
        obs, _ = env.reset()
        out = [obs["obs"], obs["instruction"]]
        for _ in range(60):
            obs, reward, term, trunc, info = env.step(random_actions(rng, 6))
            out += [obs["obs"], obs["instruction"], reward, term, trunc]
        return out

    one, two, again = play(1), play(2), play(1)
    assert all((a == b).all() for a, b in zip(one, two))
    assert all((a == b).all() for a, b in zip(one, again))
    other = play(1, seed=8)
    assert not all((a == b).all() for a, b in zip(one, other))


def test_reset_with_a_seed_replays_the_pool():
    env = lsa_sim.make("studio-3n3h", num_envs=3, seed=0)
    first, _ = env.reset(seed=42)
    env.step([2, 2, 2])
    env.reset()
    again, _ = env.reset(seed=42)
    assert (first["obs"] == again["obs"]).all()
    assert (first["instruction"] == again["instruction"]).all()
    fresh = lsa_sim.make("studio-3n3h", num_envs=3, seed=42)
    obs, _ = fresh.reset()
    assert (obs["obs"] == first["obs"]).all()


def test_copy_false_hands_out_the_pool_buffer():
    env = lsa_sim.make("studio", num_envs=2, seed=0, copy=False)
    a, _ = env.reset()
    b, *_ = env.step([2, 2])
    assert a["obs"] is b["obs"]
    copied = lsa_sim.make("studio", num_envs=2, seed=0)
    c, _ = copied.reset()
    d, *_ = copied.step([2, 2])
    assert c["obs"] is not d["obs"]


def test_set_instructions_chooses_the_next_episodes():
    env = lsa_sim.make("studio-2n2h", num_envs=4, seed=9)
    env.set_instructions([3, 2, -1, 0])
    obs, _ = env.reset()
    assert list(obs["instruction"][[0, 1, 3]]) == [3, 2, 0]
    # Used once: a plain reset draws again (uniform instructions: not all four stay the same
    # over a few resets).
    seen = set()
    for _ in range(8):
        obs, _ = env.reset()
        seen.add(int(obs["instruction"][0]))
    assert len(seen) > 1


def test_the_same_episode_from_rust_and_from_python_is_byte_identical(tmp_path):
    actions = [2, 2, 0, 2, 2, 2, 1, 1, 2, 2, 2, 2, 0, 2, 2, 2, 2, 2, 2, 2]
    for map_name, stream, instruction, heading in [
        ("studio-2n2h", 2, 0, False),
        ("studio", 0, 3, False),
        ("maze-2n2h", 1, 2, True),
    ]:
        env = lsa_sim.make(map_name, num_envs=3, seed=11, random_heading=heading)
        wanted = [-1, -1, -1]
        wanted[stream] = instruction
        env.set_instructions(wanted)
        obs, _ = env.reset()
        python = [obs["obs"][stream].copy()]
        ended_at = None
        for t, a in enumerate(actions):
            obs, _, term, trunc, _ = env.step(np.full(3, a))
            if term[stream] or trunc[stream]:
                ended_at = t + 1
                break
            python.append(obs["obs"][stream].copy())
        out = tmp_path / f"{map_name}.bin"
        cmd = [
            str(actor_binary()), "replay", "--map", map_name, "--seed", "11",
            "--stream", str(stream), "--instruction", str(instruction),
            "--actions", ",".join(map(str, actions)), "--out", str(out),
        ]
        if heading:
            cmd.append("--random-heading")
        subprocess.run(cmd, check=True, capture_output=True)
        rust = np.fromfile(out, dtype=np.uint8).reshape(-1, *STACK)
        # Rust also writes the terminal observation; Python returns the next episode's there.
        expected_len = len(rust) - 1 if ended_at is not None else len(rust)
        assert len(python) == expected_len, (map_name, len(python), len(rust))
        for t, (p, r) in enumerate(zip(python, rust)):
            assert (p == r).all(), f"{map_name}: step {t} differs"


def wilson(successes, n, z=1.959964):
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return centre - half, centre + half


def test_a_random_agent_from_python_matches_actor_random():
    # Python plays 100,000 episodes with pixels; Rust's random agent 1,000,000 without.
    map_name, episodes, n = "studio-2n2h", 100_000, 128
    env = lsa_sim.make(map_name, num_envs=n, seed=3, num_threads=2, copy=False)
    rng = np.random.default_rng(3)
    env.reset()
    tries = np.zeros(4, dtype=np.int64)
    wins = np.zeros(4, dtype=np.int64)
    while tries.sum() < episodes:
        _, _, term, trunc, info = env.step(random_actions(rng, n))
        done = term | trunc
        np.add.at(tries, info["target"][done], 1)
        np.add.at(wins, info["target"][done & info["success"]], 1)
    report = subprocess.run(
        [str(actor_binary()), "random", "--map", map_name, "--episodes", "1000000",
         "--threads", "2", "--seed", "3", "--json"],
        check=True, capture_output=True, text=True,
    )
    rust = json.loads(report.stdout)["targets"]
    for k, target in enumerate(rust):
        lo, hi = wilson(wins[k], tries[k])
        rust_lo, rust_hi = target["ci95"]
        assert lo <= rust_hi and rust_lo <= hi, (
            f"{target['name']}: Python {wins[k]}/{tries[k]} [{lo:.4f}, {hi:.4f}] vs "
            f"Rust {target['success_rate']:.4f} [{rust_lo:.4f}, {rust_hi:.4f}]"
        )


def test_gymnasium_env_checker_passes_on_the_single_env():
    env = gymnasium.make("lsa_sim/studio-2n2h-v0", render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    messages = [str(w.message) for w in caught]
    assert not messages, messages


def test_the_single_env_ends_its_episode_and_takes_an_instruction():
    env = gymnasium.make("lsa_sim/studio-v0")
    obs, info = env.reset(seed=4, options={"instruction": 2})
    assert obs["instruction"] == 2
    for _ in range(25):
        obs, reward, terminated, truncated, info = env.step(1)
        if terminated or truncated:
            break
    assert truncated and info["elapsed_step"] == 25 and not info["success"]
    with pytest.raises(ValueError, match="auto-reset is off: call reset first"):
        env.step(1)
    obs, _ = env.reset()
    env.step(1)


def test_render_gives_the_frame_and_the_map_from_above():
    env = lsa_sim.make("studio-2n2h", num_envs=2, seed=0)
    obs, _ = env.reset()
    for _ in range(3):
        env.step([2, 0])
    frame, top = env.render(env_id=1)
    assert frame.shape == (42, 42, 3) and frame.dtype == np.uint8
    assert top.shape == (320, 320, 3) and top.dtype == np.uint8
    assert len(np.unique(top.reshape(-1, 3), axis=0)) > 5
    newest = env._obs[1].reshape(4, 4, 42, 42)[3]
    assert (frame == np.moveaxis(newest[:3], 0, -1)).all()


def test_layout_names_the_targets_and_the_agent_moves():
    env = lsa_sim.make("studio-2n2h", num_envs=1, seed=0)
    env.reset()
    start = env.layout()
    # V1's start, facing 259.19 degrees (SPEC section 3).
    assert start["agent"][:2] == (420.0, 420.0)
    assert start["agent"][2] == pytest.approx(259.19, abs=0.01)
    assert [t[1:3] for t in start["targets"]] == [
        ("Card", "normal"), ("Armor", "normal"), ("Skull", "hard"), ("Bonus", "hard")
    ]
    for _, _, difficulty, x, y in start["targets"]:
        if difficulty == "hard":
            assert math.hypot(x - 420, y - 420) >= 450
    env.step([1])
    env.step([2])
    env.step([2])
    moved = env.layout()
    assert moved["steps"] == 3 and moved["agent"][:2] != start["agent"][:2]


@pytest.mark.parametrize(
    "call, error, message",
    [
        (lambda: lsa_sim.make("studio-9", 4), ValueError, "unknown map \"studio-9\"; the maps are studio, "),
        (lambda: lsa_sim.make("studio", 0), ValueError, "num_envs must be at least 1, got 0"),
        (lambda: lsa_sim.make("studio", 2, num_threads=0), ValueError, "num_threads must be at least 1"),
        (lambda: lsa_sim.make("studio", 2).step([0, 1]), ValueError, "call reset before step"),
    ],
)
def test_bad_construction_is_one_line(call, error, message):
    with pytest.raises(error) as caught:
        call()
    text = str(caught.value)
    assert message in text and "\n" not in text, text


@pytest.mark.parametrize(
    "actions, message",
    [
        ([0, 1], "actions must have shape (3,), got (2,)"),
        ([[0, 1, 2]], "actions must have shape (3,), got (1, 3)"),
        ([0, 3, 1], "action 3 of env 1 is not one of 0 (turn left), 1 (turn right), 2 (forward)"),
        ([0, -1, 1], "action -1 of env 1 is not one of"),
        ([0.0, 1.0, 2.0], "actions must be integers, got dtype float64"),
        (["a", "b", "c"], "actions must be integers, got dtype <U1"),
    ],
)
def test_bad_actions_are_one_line_and_move_nothing(actions, message):
    env = lsa_sim.make("studio", 3, seed=0)
    before, _ = env.reset(seed=0)
    with pytest.raises(ValueError) as caught:
        env.step(actions)
    assert message in str(caught.value) and "\n" not in str(caught.value)
    # Nothing moved: the next good step equals a fresh pool's first step.
    fresh = lsa_sim.make("studio", 3, seed=0)
    fresh.reset(seed=0)
    assert (env.step([2, 2, 2])[0]["obs"] == fresh.step([2, 2, 2])[0]["obs"]).all()


def test_bad_instructions_and_render_arguments_are_one_line():
    env = lsa_sim.make("studio-2n2h", 2, seed=0)
    with pytest.raises(ValueError, match=r"instruction 4 of env 1 is not a target index 0\.\.4"):
        env.set_instructions([0, 4])
    with pytest.raises(ValueError, match=r"instructions must have shape \(2,\)"):
        env.set_instructions([0])
    env.reset()
    with pytest.raises(IndexError, match=r"env_id 2 not in 0\.\.2"):
        env.render(env_id=2)
    with pytest.raises(ValueError, match="size 10 is not in 64..=4096 pixels"):
        env.render(size=10)
    with pytest.raises(ValueError, match="reset takes no options"):
        env.reset(options={"instruction": 1})
