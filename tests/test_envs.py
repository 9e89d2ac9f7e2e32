"""The gymnasium environments (mjfault.envs): the checker, determinism, divergence, the scenario's
own controller plugged in from outside, recording, rendering and vector envs."""

import json
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mjfault
import mjfault.envs
from mjfault.envs import ENVS, FaultEnv, RecordEpisodes, ScenarioController
from mjfault.envs.baselines import BASELINES, baseline_policy, episode_return

IDS = [f"mjfault/{name}" for name in ENVS]


def _episode(env, seed, policy=None, steps=None):
    """(observations, rewards, terminated, truncated, infos) of one episode."""
    obs, info = env.reset(seed=seed)
    if policy is not None:
        policy.reset()
    else:
        env.action_space.seed(seed)
    out = [[obs], [], [], [], [info]]
    k = 0
    while steps is None or k < steps:
        action = policy(obs, info) if policy is not None else env.action_space.sample()
        obs, reward, terminated, truncated, info = env.step(action)
        for lst, v in zip(out, (obs, reward, terminated, truncated, info)):
            lst.append(v)
        k += 1
        if terminated or truncated:
            break
    return out


@pytest.mark.parametrize("plant", ["mujoco", "nominal"])
@pytest.mark.parametrize("observer_outputs", [False, True])
@pytest.mark.parametrize("env_id", IDS)
def test_check_env_passes(env_id, observer_outputs, plant):
    """With and without the observers' outputs (and the reference) in the observation."""
    env = gym.make(env_id, plant=plant, observer_outputs=observer_outputs, observe_reference=observer_outputs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings are failures too, but for its
        # advice to normalise the action box: the box is the actuators' physical range, on
        # purpose (gymnasium.wrappers.RescaleAction normalises it, README)
        warnings.filterwarnings("ignore", message=".*recommend using a symmetric and normalized space")
        check_env(env.unwrapped, skip_render_check=True)
    u = env.unwrapped
    assert env.observation_space.shape == (len(u.observation_names),)
    assert env.action_space.shape == (len(u.action_names),)
    assert np.all(np.isfinite(env.action_space.low)) and np.all(env.action_space.low < env.action_space.high)
    if observer_outputs:
        assert any(n.startswith("residual/") for n in u.observation_names)
        assert u.observation_names[-1] == f"reference/{u.tracking.name}"
    env.close()


@pytest.mark.parametrize("plant", ["mujoco", "nominal"])
@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_episode_bit_for_bit(env_id, plant):
    a, b = (_episode(gym.make(env_id, plant=plant, observer_outputs=True), seed=7, steps=300) for _ in range(2))
    for x, y in zip(a[0], b[0]):
        assert x.tobytes() == y.tobytes()
    assert np.array(a[1]).tobytes() == np.array(b[1]).tobytes()
    assert a[4][0]["faults_drawn"] == b[4][0]["faults_drawn"]
    for x, y in zip(a[4][1:], b[4][1:]):
        assert x["faults"] == y["faults"] and x["y_clean"].tobytes() == y["y_clean"].tobytes()
    other = _episode(gym.make(env_id, plant=plant, observer_outputs=True), seed=8, steps=300)
    assert other[4][0]["seed"] != a[4][0]["seed"]


def test_faults_are_drawn_per_episode_and_act_on_the_plant():
    env = gym.make("mjfault/Car4WS-v0")
    drawn = []
    for seed in range(12):
        _, info = env.reset(seed=seed)
        drawn.append(info["faults_drawn"])
        assert list(info["faults"]) == ["noise", "f_front", "f_rear"]  # every episode, every candidate
    names = {f[0]["name"] for f in drawn if f}
    assert names == {"f_front", "f_rear"}  # both candidates occur
    assert any(not f for f in drawn)  # and healthy episodes
    shapes = {(f[0]["shape"], f[0]["profile"]["kind"]) for f in drawn if f}
    assert shapes == {("abrupt", "step"), ("incipient", "exponential")}  # one vocabulary, the profile kept
    for f in drawn:
        if f:
            assert 1.0 <= f[0]["start"] <= 7.0
            m = abs(f[0]["profile"]["value"])
            assert (0.005 <= m <= 0.02) if f[0]["name"] == "f_front" else (0.003 <= m <= 0.01)
    # an abrupt fault acts: after its onset the applied steering differs from the command by it
    seed = next(s for s, f in enumerate(drawn) if f and f[0]["profile"]["kind"] == "step")
    fault = drawn[seed][0]
    policy = ScenarioController(env)
    _episode(env, seed, policy)
    r = env.unwrapped.episode_result()
    channel = r.input_names.index(fault["channels"][0])
    after = r.t >= fault["start"] + 1e-9
    np.testing.assert_array_equal(r.u_applied[after, channel], r.u_cmd[after, channel] + fault["profile"]["value"])
    assert np.all(r.u_applied[~after, channel] == r.u_cmd[~after, channel])
    assert r.faults_true[fault["name"]][after][0] == fault["profile"]["value"]


@pytest.mark.parametrize("plant", ["mujoco", "nominal"])
def test_nan_and_divergence_terminate_with_a_reason(plant):
    env = gym.make("mjfault/HydraulicSlider-v0", plant=plant)
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(1))
    obs, reward, terminated, truncated, info = env.step(np.array([np.nan]))
    assert terminated and not truncated
    assert "diverged" in info["reason"] and "control/commanded" in info["reason"]
    assert env.observation_space.contains(obs)
    with pytest.raises(mjfault.ConfigError, match="call reset"):
        env.step(np.zeros(1))
    # a plant driven past its bounds (a huge command) ends the episode the same way
    env.reset(seed=0)
    for _ in range(2000):
        obs, reward, terminated, truncated, info = env.step(np.array([1e300]))
        if terminated or truncated:
            break
    assert terminated and info["reason"]
    assert env.observation_space.contains(obs)


def test_leaving_the_safe_set_terminates():
    env = gym.make("mjfault/CarLaneKeeping-v0", plant="nominal", safe_error=0.05)
    env.reset(seed=1)
    for _ in range(1500):
        _, _, terminated, truncated, info = env.step(np.array([0.3, 0.0]))
        if terminated or truncated:
            break
    assert terminated and "safe set" in info["reason"]


SCENARIO_ENVS = [(e.scenario, plant) for e in ENVS.values() for plant in ("mujoco", "nominal")]


@pytest.mark.parametrize(("scenario", "plant"), SCENARIO_ENVS)
def test_the_scenarios_own_controller_from_outside_reproduces_the_run(scenario, plant):
    """An episode with the scenario's faults, driven by its own controller built outside the
    env, is the run of ``mjfault run`` (the API's run, the same pipeline): to 1e-12 (in fact
    bit for bit: the same operations in the same order)."""
    run = mjfault.run(scenario, plant=plant, seed=0)
    # (the reward is not what is compared: a cap for a tracked state the envelope may not bound)
    env = FaultEnv(scenario, plant, faults="scenario", tracking=mjfault.envs.Tracking("state", run.state_names[0], "zero"),
                   error_cap=1e3)
    out = _episode(env, seed=0, policy=ScenarioController(env))
    assert out[3][-1] and not any(out[2])
    s = env.session
    n = run.n
    assert s.k == n - 1  # every instant sensed; the last takes no action
    for name in ("state", "y_clean", "y_meas"):
        np.testing.assert_allclose(getattr(s, name)[:n], getattr(run, name), rtol=0, atol=1e-12)
    for name in ("u_cmd", "u_applied"):
        np.testing.assert_allclose(getattr(s, name)[:n - 1], getattr(run, name)[:n - 1], rtol=0, atol=1e-12)
    for key, v in run.faults_est.items():
        np.testing.assert_allclose(s.faults_est[key][:n], v, rtol=0, atol=1e-12)
    for key, v in run.residuals.items():
        np.testing.assert_allclose(s.residuals[key][:n], v, rtol=0, atol=1e-12)
    # the observation is the measured output the controller saw, at every instant
    ny = len(run.output_names)
    seen = np.array(out[0])[:, :ny]
    finite = np.isfinite(run.y_meas)
    assert np.array_equal(seen[finite], run.y_meas[finite])
    assert env.observation_names[:ny] == tuple(f"y/{n}" for n in run.output_names)


def test_the_cli_run_is_the_env_episode(tmp_path):
    """Against the files ``mjfault run`` writes, for one scenario."""
    name = "car-4ws-faults-apart-dry"
    subprocess.run([sys.executable, "-m", "mjfault.cli", "run", name, "--plant", "nominal", "--out",
                    str(tmp_path)], check=True, capture_output=True)
    recorded = mjfault.read_npz(tmp_path / f"{name}.nominal.npz")
    env = FaultEnv(name, "nominal")
    _episode(env, seed=0, policy=ScenarioController(env))
    n = recorded.n
    np.testing.assert_allclose(env.session.state[:n], recorded.state, rtol=0, atol=1e-12)
    np.testing.assert_allclose(env.session.u_applied[:n - 1], recorded.u_applied[:n - 1], rtol=0, atol=1e-12)


def test_record_episodes_writes_runs_inspect_reads(tmp_path):
    env = RecordEpisodes(gym.make("mjfault/Car4WS-v0", plant="nominal"), tmp_path)
    _episode(env, seed=3, policy=ScenarioController(env))
    env.reset(seed=4)
    for _ in range(10):
        env.step(np.zeros(2))
    env.close()  # the second, unfinished episode is written too
    assert len(env.paths) == 2
    first = mjfault.read_rrd(env.paths[0]["rrd"])
    npz = mjfault.read_npz(env.paths[0]["npz"])
    assert npz.n == 1000 and first.result.n == npz.n
    assert mjfault.read_npz(env.paths[1]["npz"]).n == 10
    out = subprocess.run([sys.executable, "-m", "mjfault.cli", "inspect", str(env.paths[0]["rrd"])],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


RENDER = """
import json, gymnasium as gym, numpy as np, mjfault.envs
env = gym.make("mjfault/Car4WS-v0", render_mode="rgb_array", width=160, height=120)
env.reset(seed=0)
env.step(np.zeros(2))
frame = env.render()
print(json.dumps([list(frame.shape), str(frame.dtype), float(frame.std())]))
env.close()
"""


def test_render_rgb_array():
    """In a process of its own: MuJoCo picks its OpenGL backend when it is imported (MUJOCO_GL;
    EGL where there is no display, as on CI)."""
    import os

    env = dict(os.environ)
    if not env.get("DISPLAY"):
        env.setdefault("MUJOCO_GL", "egl")
    out = subprocess.run([sys.executable, "-c", RENDER], capture_output=True, text=True, env=env)
    if out.returncode != 0:
        last = (out.stderr.strip().splitlines() or ["?"])[-1]
        if "GL" in out.stderr or "EGL" in out.stderr or "display" in out.stderr.lower():
            pytest.skip(f"MuJoCo's renderer has no OpenGL context here (MUJOCO_GL={env.get('MUJOCO_GL')}): {last}")
        raise AssertionError(out.stderr)
    shape, dtype, std = json.loads(out.stdout.strip().splitlines()[-1])
    assert shape == [120, 160, 3] and dtype == "uint8"
    assert std > 1.0  # a scene, not a blank frame
    with pytest.raises(mjfault.ConfigError, match="no geometry"):
        gym.make("mjfault/Car4WS-v0", plant="nominal", render_mode="rgb_array")


RENDER_ERROR = """
import gymnasium as gym, mjfault, mjfault.envs
env = gym.make("mjfault/Car4WS-v0", render_mode="rgb_array", width=64, height=48)
env.reset(seed=0)
try:
    print("image", env.render().shape)
except mjfault.ConfigError as exc:
    print("error", exc)
"""


@pytest.mark.parametrize("gl", [None, "osmesa"])
def test_rendering_without_an_opengl_context_is_a_one_line_error_naming_mujoco_gl(gl):
    """Without MUJOCO_GL (and no display) MuJoCo cannot make a context; with osmesa it needs a
    library that may be missing. Either way: an image, or one line naming MUJOCO_GL."""
    import os

    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    if gl is not None:
        env["MUJOCO_GL"] = gl
    out = subprocess.run([sys.executable, "-c", RENDER_ERROR], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    line = out.stdout.strip().splitlines()[-1]
    if line.startswith("error"):
        assert "MUJOCO_GL" in line and "egl" in line
    else:
        assert line == "image (48, 64, 3)"
    if "DISPLAY" not in os.environ:
        with pytest.raises(mjfault.ConfigError, match="needs a display"):
            gym.make("mjfault/Car4WS-v0", render_mode="human")


@pytest.mark.parametrize("vector", ["sync", "async"])
def test_gymnasium_vector_envs(vector):
    make = [lambda: gym.make("mjfault/UAVLongitudinal-v0", plant="nominal", observer_outputs=True)] * 2
    envs = gym.vector.SyncVectorEnv(make) if vector == "sync" else gym.vector.AsyncVectorEnv(make)
    obs, infos = envs.reset(seed=[5, 6])
    assert obs.shape == (2, envs.single_observation_space.shape[0])
    single = gym.make("mjfault/UAVLongitudinal-v0", plant="nominal", observer_outputs=True)
    first, _ = single.reset(seed=6)
    assert obs[1].tobytes() == first.tobytes()
    envs.action_space.seed(0)
    for _ in range(20):
        obs, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())
    assert np.all(np.isfinite(obs)) and rewards.shape == (2,)
    envs.close()


def test_bad_env_arguments_are_one_line_errors():
    for kwargs, needle in (({"plant": "ode"}, "plant = 'ode'"), ({"faults": "random"}, "faults = 'random'"),
                           ({"render_mode": "human"}, "render_mode"), ({"safe_error": -1.0}, "safe_error")):
        with pytest.raises(mjfault.ConfigError, match=needle):
            gym.make("mjfault/Car4WS-v0", **kwargs)
    env = gym.make("mjfault/Car4WS-v0")
    env.reset(seed=0)
    with pytest.raises(mjfault.ConfigError, match="2 real numbers"):
        env.step(np.zeros(3))
    with pytest.raises(mjfault.ConfigError, match="real numbers"):  # (its imaginary part was dropped)
        env.step(np.array([0.01 + 1j, 0.0]))
    with pytest.raises(mjfault.ConfigError, match="no metrics.tracking"):
        FaultEnv("uav-model-1")


def _sine_actions(space, n, steps):
    lo, hi = space.low, space.high
    mid = (lo + hi) / 2
    return [np.stack([mid + 0.02 * (hi - lo) * np.sin(0.01 * k + i) for i in range(n)]) for k in range(steps)]


@pytest.mark.parametrize(("env_id", "plant", "steps"), [("mjfault/Car4WS-v0", "mujoco", 1000),
                                                        ("mjfault/FlexibleLink-v0", "mujoco", 300),
                                                        ("mjfault/HydraulicSlider-v0", "nominal", 300)])
def test_native_vector_env_is_the_single_envs_bit_for_bit(env_id, plant, steps):
    """Sub-env i of the native vector env (the batched engine: compiled, mujoco.batch; one by one
    on the nominal plant) is the single env's episode with seed 11 + i and the same actions."""
    N = 3
    # (autoreset off: an episode that ends stays the one compared; autoresets: the tests below)
    venv = gym.make_vec(env_id, N, plant=plant, observer_outputs=True, observe_reference=True,
                        autoreset_mode="Disabled")
    assert isinstance(venv, mjfault.envs.FaultVectorEnv)
    obs, infos = venv.reset(seed=11)
    drawn = infos["faults_drawn"]
    assert venv.engine.startswith("batch" if plant == "mujoco" else "one by one")
    actions = _sine_actions(venv.single_action_space, N, steps)
    seen, rewards, done = [obs], [], []
    for a in actions:
        obs, r, terminated, truncated, infos = venv.step(a)
        seen.append(obs), rewards.append(r), done.append(terminated | truncated)
        if (terminated | truncated).all():
            break
    if env_id == "mjfault/Car4WS-v0":
        assert done[-1].all() and len(done) == 1000  # the whole episode, truncated together
    for i in range(N):
        env = gym.make(env_id, plant=plant, observer_outputs=True, observe_reference=True)
        o, info = env.reset(seed=11 + i)
        assert o.tobytes() == seen[0][i].tobytes() and info["faults_drawn"] == drawn[i]
        for k in range(len(rewards)):
            o, r, terminated, truncated, info = env.step(actions[k][i])
            assert o.tobytes() == seen[k + 1][i].tobytes(), (i, k)
            assert np.float64(r).tobytes() == rewards[k][i].tobytes(), (i, k)
            assert (terminated or truncated) == done[k][i]
            if terminated or truncated:
                break
        single, batched = env.unwrapped.episode_result(), venv.episode_result(i)
        assert single.n == batched.n and single.state.tobytes() == batched.state.tobytes()
    venv.close()


def _replay(env_id, kwargs, i, seed, trace):
    """Sub-env i's trace [(kind, action, obs, reward, terminated, truncated)] against the single env:
    reset(seed=seed) first, then reset() (its own generator) at each restart, the same actions."""
    env = gym.make(env_id, **kwargs)
    o, _ = env.reset(seed=seed)
    for k, (kind, action, obs, reward, terminated, truncated) in enumerate(trace):
        if kind == "restart":
            o, _ = env.reset()
            assert (reward, terminated, truncated) == (0.0, False, False), (i, k)
        else:
            o, r, te, tr, _ = env.step(action)
            assert np.float64(r).tobytes() == np.float64(reward).tobytes(), (i, k)
            assert (te, tr) == (terminated, truncated), (i, k)
        assert o.tobytes() == obs.tobytes(), (i, k)
    env.close()


def test_the_native_vector_env_autoresets_each_sub_env_as_the_single_env_resets():
    """gymnasium's next-step autoreset: sub-env 1 leaves its envelope (full steering) and restarts
    while the others run on; every episode truncates after 2 s and restarts. Each sub-env is the
    single env with reset(seed=11 + i), then reset() at each restart, bit for bit."""
    env_id, N = "mjfault/CarLaneKeeping-v0", 3
    kwargs = {"plant": "mujoco", "overrides": {"duration": 2.0}, "observer_outputs": True}
    venv = gym.make_vec(env_id, N, **kwargs)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    obs, _ = venv.reset(seed=11)
    assert venv.engine.startswith("batch")
    traces = [[] for _ in range(N)]
    ended = np.zeros(N, dtype=bool)
    space = venv.single_action_space
    for k in range(450):
        actions = np.stack([space.high if i == 1 else 0.1 * np.sin(0.02 * k + i) * space.high for i in range(N)])
        obs, rewards, terminated, truncated, _ = venv.step(actions)
        for i in range(N):
            traces[i].append(("restart" if ended[i] else "step", actions[i], obs[i].copy(), rewards[i],
                              terminated[i], truncated[i]))
        ended = terminated | truncated
    assert sum(t[0] == "restart" for t in traces[1]) >= 5  # sub-env 1 restarted many times
    assert sum(t[0] == "restart" for t in traces[0]) == 2  # the others at each truncation
    assert venv.cohorts > 3
    for i in range(N):
        _replay(env_id, kwargs, i, 11 + i, traces[i])
    venv.close()


def test_a_partial_reset_restarts_only_the_masked_sub_envs():
    """autoreset mode DISABLED and reset_mask: sub-env 1 restarts at step 60 (its own generator),
    the others go on in their cohort; each is the single env bit for bit."""
    env_id, N = "mjfault/Car4WS-v0", 3
    kwargs = {"plant": "mujoco"}
    venv = gym.make_vec(env_id, N, autoreset_mode="Disabled", **kwargs)
    obs, _ = venv.reset(seed=5)
    traces = [[] for _ in range(N)]
    space = venv.single_action_space
    for k in range(120):
        if k == 60:
            last = obs
            obs, infos = venv.reset(options={"reset_mask": np.array([False, True, False])})
            assert infos["_seed"].tolist() == [False, True, False]
            assert obs[0].tobytes() == last[0].tobytes() and obs[2].tobytes() == last[2].tobytes()
            traces[1].append(("restart", None, obs[1].copy(), 0.0, False, False))
            continue
        actions = np.stack([0.05 * np.sin(0.05 * k + i) * space.high for i in range(N)])
        obs, rewards, terminated, truncated, _ = venv.step(actions)
        for i in range(N):
            traces[i].append(("step", actions[i], obs[i].copy(), rewards[i], terminated[i], truncated[i]))
    for i in range(N):
        _replay(env_id, kwargs, i, 5 + i, traces[i])
    with pytest.raises(mjfault.ConfigError, match="autoreset_mode"):
        gym.make_vec(env_id, 2, autoreset_mode="sometimes")
    venv.close()


def test_the_readme_env_table_is_the_registry():
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    for row in mjfault.envs.table_rows():
        assert row in readme, row


def test_bad_env_and_vector_env_inputs_are_one_line_errors():
    """Issue 25's classes: each is refused with a one-line error, never taken (or aborting)."""
    for kwargs, needle in (({"tracking": "x"}, "tracking = 'x'"), ({"divergence_reward": float("nan")},
                                                                   "divergence_reward"),
                           ({"divergence_reward": 0.5}, "divergence_reward = 0.5; allowed: a finite number <= 0"),
                           ({"render_mode": "rgb_array", "width": -5}, "width = -5"),
                           ({"render_mode": "rgb_array", "height": 0}, "height = 0"),
                           ({"width": True}, "width = True"), ({"safe_error": float("nan")}, "safe_error")):
        with pytest.raises(mjfault.ConfigError, match=needle):
            gym.make("mjfault/Car4WS-v0", **kwargs)
    envs = gym.make_vec("mjfault/Car4WS-v0", 2, vectorization_mode="vector_entry_point")
    for seed in (1.5, [0, 1.0], [0], "0", True):
        with pytest.raises(mjfault.ConfigError, match="seed"):
            envs.reset(seed=seed)
    for mask in (np.ones(3, bool), [True, True], np.ones(2), np.ones((2, 1), bool)):
        with pytest.raises(mjfault.ConfigError, match="reset_mask"):
            envs.reset(seed=0, options={"reset_mask": mask})
    envs.reset(seed=0)
    with pytest.raises(mjfault.ConfigError, match="complex"):
        envs.step(np.zeros((2, 2)) + 1j)
    envs.close()


@pytest.mark.parametrize("env_id", sorted(f"mjfault/{name}" for name in ENVS))
def test_no_fixed_policy_beats_the_scenarios_controller_and_leaving_at_once_is_worst(env_id):
    """Issue 29's reward hacking: leaving the safe set early used to cost nothing. Over two seeds
    (the fault distribution's draws), MuJoCo plant, measured margins (README, Environments): the
    controller's mean return is the best and leaving the envelope at once the worst."""
    overrides = {"duration": 5.0} if env_id == "mjfault/FlexibleLink-v0" else None  # (20 000 steps a run)
    env = gym.make(env_id, plant="mujoco", overrides=overrides)
    returns, lengths = {}, {}
    for name in BASELINES:
        got = []
        for seed in (0, 1):
            total, lengths[name, seed] = episode_return(env, name, seed)
            got.append(total)
        returns[name] = float(np.mean(got))
    others = [returns[n] for n in ("zero", "random", "leave")]
    assert returns["controller"] > max(others), returns
    assert returns["leave"] < min(returns[n] for n in ("zero", "random", "controller")), returns
    n = env.unwrapped.session.n
    assert all(lengths["controller", s] == n - 1 for s in (0, 1))  # it keeps the plant in its envelope
    assert all(lengths["leave", s] < n - 1 for s in (0, 1))  # and the full action leaves it
    env.close()


def test_the_reward_is_per_unit_time_and_an_early_end_costs_every_step_left():
    returns = {}
    for dt in (0.01, 0.02):
        env = gym.make("mjfault/CarLaneKeeping-v0", plant="nominal", overrides={"control_dt": dt})
        u = env.unwrapped
        assert u.error_cap == 6.0  # lateral_deviation in [-3, 3] m
        obs, info = env.reset(seed=3)
        controller = baseline_policy("controller", env, 3)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(controller(obs, info))
            assert reward == -min(abs(info["tracking_error"]), u.error_cap) * dt
            total, done = total + reward, terminated or truncated
        returns[dt] = total
    # the integral of |e| over the run: the same whatever the control period (measured: 1.0 %
    # apart, -1.1522 and -1.1405 m s; the control loop itself differs at 20 ms; 5 % allowed)
    assert returns[0.01] == pytest.approx(returns[0.02], rel=0.05)
    env = gym.make("mjfault/CarLaneKeeping-v0", plant="nominal")
    u = env.unwrapped
    env.reset(seed=3)
    for k in range(100):
        env.step(np.zeros(2))
    _, reward, terminated, _, info = env.step(np.array([np.nan, 0.0]))
    assert terminated and "diverged" in info["reason"]
    assert reward == pytest.approx(-u.error_cap * (u.duration - 100 * u.control_dt + u.control_dt), rel=1e-12)


@pytest.mark.parametrize("env_id", IDS)
def test_the_spec_serialises_pickles_and_limits_the_episode_where_it_ends(env_id):
    import pickle

    spec = gym.spec(env_id)
    assert spec.entry_point == "mjfault.envs:make_env" and spec.vector_entry_point == "mjfault.envs:make_vector_env"
    assert gym.envs.registration.EnvSpec.from_json(spec.to_json()) == spec
    assert pickle.loads(pickle.dumps(spec)) == spec
    env = gym.make(env_id, plant="nominal")
    # the env's own truncation: after n - 1 steps (the last instant takes no action)
    assert env.spec.max_episode_steps == int(round(env.unwrapped.duration / env.unwrapped.control_dt))
    json.loads(env.spec.to_json())  # the made env's spec too (its kwargs: plant = "nominal")
    env.close()


def test_normalised_spaces_act_as_the_physical_ones():
    """normalize=True: actions in [-1, 1], observations scaled by the envelope or the healthy run;
    the scenario's controller through it gets the physical run's return (to round-off: 4.5e-15
    relative measured on the slider), the vector env is still the single env bit for bit."""
    env_id = "mjfault/HydraulicSlider-v0"
    kwargs = {"plant": "nominal", "observer_outputs": True, "overrides": {"duration": 3.0}}
    env = gym.make(env_id, normalize=True, **kwargs)
    u = env.unwrapped
    assert env.action_space.low.tolist() == [-1.0] and env.action_space.high.tolist() == [1.0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(u, skip_render_check=True)
    assert u.observation_scale[0] == 0.034  # position: its envelope [-0.034, 0.034] m
    assert u.observation_scale.shape == (len(u.observation_names),) and np.all(u.observation_scale > 0)
    normal, steps = episode_return(env, "controller", 0)
    physical, _ = episode_return(gym.make(env_id, **kwargs), "controller", 0)
    assert normal == pytest.approx(physical, rel=1e-9, abs=0)
    obs, info = env.reset(seed=0)
    policy = baseline_policy("controller", env, 0)
    worst, done = 0.0, False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy(obs, info))
        worst, done = max(worst, abs(obs[0])), terminated or truncated
    assert worst < 1.0  # the position inside its envelope: inside [-1, 1]
    venv = gym.make_vec(env_id, 2, normalize=True, **kwargs)
    obs, _ = venv.reset(seed=3)
    trace, ended = [[], []], np.zeros(2, dtype=bool)
    for k in range(200):
        a = np.array([[0.1 * np.sin(0.01 * k)], [0.02]])
        obs, rewards, terminated, truncated, _ = venv.step(a)
        for i in range(2):
            trace[i].append(("restart" if ended[i] else "step", a[i], obs[i].copy(), rewards[i], terminated[i],
                             truncated[i]))
        ended = terminated | truncated
    for i in range(2):
        _replay(env_id, dict(kwargs, normalize=True), i, 3 + i, trace[i])


def test_vector_env_ends_as_the_single_env_ends():
    """Review findings: a sub-env that left its safe set kept growing its episode result; a
    one-by-one cohort whose first sub-env diverged inside its step raised KeyError; DISABLED
    reported a truncated sub-env as terminated; SAME_STEP's final_info lacked the info's fields."""
    venv = gym.make_vec("mjfault/CarLaneKeeping-v0", 2, plant="mujoco", safe_error=0.05, autoreset_mode="Disabled")
    venv.reset(seed=1)
    ended_at = None
    for k in range(200):
        _, _, terminated, truncated, _ = venv.step(np.array([[0.3, 0.0], [0.0, 0.0]]))
        if terminated[0] and ended_at is None:
            ended_at = k
    assert ended_at is not None
    single = gym.make("mjfault/CarLaneKeeping-v0", plant="mujoco", safe_error=0.05)
    single.reset(seed=1)
    for _ in range(ended_at + 1):
        single.step(np.array([0.3, 0.0]))
    want = single.unwrapped.episode_result()
    got = venv.episode_result(0)
    assert got.n == want.n and got.state.tobytes() == want.state.tobytes() and got.status == want.status
    venv.close()
    venv = gym.make_vec("mjfault/HydraulicSlider-v0", 2, plant="nominal", autoreset_mode="Disabled")
    venv.reset(seed=0)
    _, _, terminated, truncated, infos = venv.step(np.array([[np.nan], [0.0]]))
    assert terminated.tolist() == [True, False] and "diverged" in infos["reason"][0]
    assert np.isfinite(infos["y_clean"][1]).all() and np.isnan(infos["y_clean"][0]).all()
    venv.close()
    short = {"plant": "mujoco", "overrides": {"duration": 1.5}}  # (its tracking period still inside)
    venv = gym.make_vec("mjfault/Car4WS-v0", 2, autoreset_mode="Disabled", **short)
    venv.reset(seed=0)
    for _ in range(150):
        _, _, terminated, truncated, _ = venv.step(np.zeros((2, 2)))
    assert truncated.all() and not terminated.any()
    with pytest.raises(mjfault.ConfigError, match="every episode is over"):
        venv.step(np.zeros((2, 2)))
    venv.close()
    venv = gym.make_vec("mjfault/Car4WS-v0", 2, autoreset_mode="SameStep", **short)
    venv.reset(seed=0)
    for _ in range(150):
        obs, _, terminated, truncated, infos = venv.step(np.zeros((2, 2)))
    assert truncated.all() and infos["_final_obs"].all()
    final = infos["final_info"][0]
    assert {"t", "reason", "y_clean", "faults", "alarms", "tracking_error"} <= set(final)
    assert final["t"] == pytest.approx(1.5) and infos["t"][0] == 0.0  # the ended and the new episode
    venv.close()
