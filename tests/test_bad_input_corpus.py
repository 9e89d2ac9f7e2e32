"""A corpus of bad inputs (issue 10): every one exits 2 with one line naming what is wrong.

Each case runs ``mjfault.cli.main`` in-process (so the corpus costs seconds, not a
subprocess each) and asserts the contract of the README's "Exit status": status 2, exactly
one line on stderr, starting ``mjfault``, no traceback, naming the file and the key (the
needles of the case), and nothing written. A run that would start is a failure too: the
guard below turns ``Session.reset`` (where a run allocates its arrays) into an error, so
nonsense that slips through validation shows up as exit 3, not as a long run.

The cases cover the CLI's arguments and ``--out``, ``--set`` on every section of one
scenario of each plant, user TOML files (encodings, nesting, size), and damaged or forged
``.rrd``/``.npz`` files for ``inspect`` and ``plot``. The counts (tracebacks, nonsense
accepted, errors not naming the file or key) are what ``test_corpus_counts`` reports.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from mjfault.cli import main
from mjfault.config import load_scenario
from mjfault.pipeline import run_and_write

SCENARIOS = {  # one scenario per plant and controller family
    "flexible-link-paper": "flexible_link",
    "hydraulic-slider-combined": "hydraulic_slider",
    "car-4ws-faults-together-dry": "bicycle_car",
    "car-lane-keeping-sensor-faults": "bicycle_car",
    "uav-model-1": "uav_longitudinal",
}

# (--set item, needles): applied to every scenario of SCENARIOS.
TOP_LEVEL = [
    ("duration='abc'", ["duration"]), ("duration=true", ["duration"]), ("duration=[1]", ["duration"]),
    ("duration=-1", ["duration"]), ("duration=0", ["duration"]), ("duration=nan", ["duration"]),
    ("duration=inf", ["duration"]), ("duration=1e300", ["duration"]), ("duration=1e7", ["duration"]),
    ("duration=1.00001", ["duration"]),
    ("physics_dt=0", ["physics_dt"]), ("physics_dt=-1e-3", ["physics_dt"]),
    ("physics_dt=1e-300", ["physics_dt"]), ("physics_dt='x'", ["physics_dt"]),
    ("control_dt=0", ["control_dt"]), ("control_dt=1.00001e-2", ["control_dt"]),
    ("control_dt=[1]", ["control_dt"]),
    ("seed=-1", ["seed"]), ("seed=1.5", ["seed"]), ("seed='a'", ["seed"]),
    ("seed=9223372036854775807", None),  # the largest seed is fine: see test_largest_seed
    ("name=''", ["name"]), ("name='.hidden'", ["name"]), ("name='a/b'", ["name"]),
    ("name='../x'", ["name"]), ("name='" + "x" * 101 + "'", ["name"]), ("name='a b'", ["name"]),
    ("name=5", ["name"]),
    ("plant='bogus'", ["plant", "bogus"]), ("plant=1", ["plant"]),
    ("ftc='bogus'", ["ftc", "bogus"]), ("ftc=3", ["ftc"]), ("description=5", ["description"]),
    ("bogus=1", ["bogus"]), ("initial_state=[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0]",
                              ["initial_state"]),
    ("initial_state='x'", ["initial_state"]), ("initial_state={bogus=1.0}", ["bogus"]),
    ("initial_state=[nan, 0.0, 0.0, 0.0]", ["initial_state"]),
    ("observers={}", ["observers"]), ("observers=[5]", ["observers"]), ("faults=5", ["faults"]),
    ("faults=['x']", ["faults"]), ("disturbances='x'", ["disturbances"]), ("metrics=[]", ["metrics"]),
    ("controller=5", ["controller"]), ("plant_options=5", ["plant_options"]),
    ("controller={}", ["controller", "kind"]), ("controller.kind='bogus'", ["kind", "bogus"]),
    ("controller.bogus=1", ["bogus"]),
    ("plant_options.bogus=1", ["bogus"]), ("plant_options.mujoco={bogus=1}", ["bogus"]),
    ("plant_options.nominal={bogus=1}", ["bogus"]), ("plant_options.mujoco=5", ["mujoco"]),
    ("metrics.window=[100.0, 200.0]", ["window"]), ("metrics.window=[-5.0, -1.0]", ["window"]),
    ("metrics.window=[5.0, 1.0]", ["window"]), ("metrics.window='x'", ["window"]),
    ("metrics.window=[1.0]", ["window"]), ("metrics.bogus=1", ["bogus"]),
    ("metrics.band=-1", ["band"]), ("metrics.band='x'", ["band"]),
    ("metrics.detection.0.threshold=-1", ["threshold"]),
    ("metrics.detection.0.threshold=0", ["threshold"]),
    ("metrics.detection.0.residual='bogus/x'", ["residual"]),
    ("metrics.detection.0.fault='bogus'", ["fault"]),
    ("metrics.detection.0.bogus=1", ["bogus"]),
    ("metrics.fault_windows={bogus=[0.0, 1.0]}", ["bogus"]),
    ("observers.0.kind='bogus'", ["kind", "bogus"]), ("observers.0.bogus=1", ["bogus"]),
    ("observers.0.name=''", ["name"]), ("observers.0.name=5", ["name"]),
    ("observers.9.name='x'", ["observers.9"]),
    ("faults.0.port='bogus'", ["port", "bogus"]), ("faults.0.kind='bogus'", ["kind", "bogus"]),
    ("faults.0.channels=['bogus']", ["bogus"]), ("faults.0.bogus=1", ["bogus"]),
    ("faults.0.plants=['bogus']", ["plants"]), ("faults.0.name=''", ["name"]),
    ("faults.0.start='x'", ["start"]), ("faults.0.start=nan", ["start"]),
    ("faults.0.end=-1.0", ["end"]),
    ("faults.0.profile={kind='bogus'}", ["kind", "bogus"]),
    ("faults.0.profile={kind='expression', expr='sin('}", ["expr"]),
    ("faults.0.profile={kind='expression', expr='__import__(\"os\").system(\"true\")'}", ["expr"]),
    ("faults.0.profile={kind='expression', expr='" + "-" * 3000 + "t'}", ["expr"]),
    ("faults.0.profile={kind='expression', expr='" + "t+" * 3000 + "t'}", ["expr"]),
    ("faults.0.profile={kind='expression', expr='" + "(" * 100 + "t" + ")" * 100 + "'}", ["expr"]),
    ("faults.0.profile={kind='expression', expr='t.__class__'}", ["expr"]),
    ("faults.0.profile={kind='expression', expr='bogus(t)'}", ["bogus"]),
    ("faults.0.profile={kind='step', value='x'}", ["value"]),
    ("metrics.x=" + "[" * 5000 + "]" * 5000, ["nested"]),
    ("metrics.x=" + "{a=" * 100 + "1" + "}" * 100, ["nested"]),
]

# Keys of one scenario only (its plant's options, its controller, its observers).
SPECIFIC = {
    "flexible-link-paper": [
        ("controller.kind='none'", ["controller", "inputs"]),
        ("controller.inputs.motor.expr='t*'", ["expr"]),
        ("controller.inputs.bogus={kind='expression', expr='t'}", ["bogus"]),
        ("observers.0.design='bogus'", ["design", "bogus"]),
        ("observers.0.delta=-1", ["delta"]),
        ("faults.4.std=-1", ["std"]), ("faults.4.std='x'", ["std"]),
        ("faults.2.weights=[0.1]", ["weights"]),
        ("faults.2.episode=[5.0]", ["episode"]),
        ("faults.0.profile.pieces=[]", ["pieces"]),
        ("faults.0.profile.pieces.0.until='x'", ["until"]),
        ("metrics.detection.0.residual='smo/bogus'", ["residual", "smo/bogus"]),
        ("plant_options.nominal={model='bogus'}", ["model"]),
    ],
    "hydraulic-slider-combined": [
        ("controller.kind='none'", ["ftc"]),
        ("controller.kp='x'", ["kp"]), ("controller.kp=nan", ["kp"]),
        ("controller.input='bogus'", ["bogus"]), ("controller.output='bogus'", ["bogus"]),
        ("controller.compensation.bogus=1", ["bogus"]),
        ("controller.compensation.actuator.estimate='bogus/fa'", ["bogus/fa"]),
        ("controller.compensation.sensor.threshold=-1", ["threshold"]),
        ("observers.0.rho_a=-1", ["rho_a"]), ("observers.1.faults=['bogus']", ["bogus"]),
        ("plant_options.mujoco={drive='bogus'}", ["drive", "bogus"]),
        ("metrics.tracking.periods=[[100.0, 200.0]]", ["periods"]),
        ("metrics.tracking.periods=[[-5.0, -1.0]]", ["periods"]),
        ("metrics.tracking.modes=['bogus']", ["bogus"]),
        ("metrics.tracking.state='bogus'", ["bogus"]),
        ("metrics.fault_windows.fa=[100.0, 200.0]", ["fault_windows"]),
        ("metrics.fault_windows.fa=[-5.0, -1.0]", ["fault_windows"]),
    ],
    "car-4ws-faults-together-dry": [
        ("plant_options.road={name='straight', ds=1e-7}", ["ds"]),
        ("plant_options.road='bogus'", ["bogus"]),
        ("plant_options.road={name='straight', bogus=1}", ["bogus"]),
        ("plant_options.speed=-1", ["speed"]), ("plant_options.mu=-0.5", ["mu"]),
        ("plant_options.vehicle='bogus'", ["vehicle", "bogus"]),
        ("plant_options.nominal={model='bogus'}", ["model", "bogus"]),
        ("plant_options.mujoco={xml_path='/nonexistent.xml'}", ["xml_path", "nonexistent"]),
        ("disturbances.0.acts_on.nominal={bogus=1.0}", ["bogus"]),
        ("disturbances.0.acts_on.mujoco={bogus=1.0}", ["bogus"]),
        ("disturbances.0.profile={kind='bogus'}", ["bogus"]),
        ("disturbances.0.bogus=1", ["bogus"]),
        ("controller.observer='bogus'", ["observer", "bogus"]),
        ("controller.reallocation.thresholds={nominal=[-1.0, 1.0], mujoco=[1.0, 1.0]}", ["thresholds"]),
        ("controller.reallocation.faulty='bogus'", ["faulty", "bogus"]),
        ("observers.0.measured='bogus'", ["measured", "bogus"]),
        ("observers.0.speed_kmh=-1", ["speed_kmh"]),
        ("metrics.detection.0.threshold={nominal=-1.0, mujoco=1.0}", ["threshold"]),
        ("metrics.detection.0.threshold={nominal=1.0}", ["threshold"]),
        ("metrics.output_windows.yaw_rate=[[100.0, 200.0]]", ["output_windows"]),
        ("metrics.output_windows.bogus=[[0.0, 1.0]]", ["bogus"]),
        ("metrics.tracking.periods=[[5.0, 1.0]]", ["periods"]),
    ],
    "car-lane-keeping-sensor-faults": [
        ("ftc='bogus'", ["ftc"]),
        ("controller.kind='none'", ["ftc"]),
        ("controller.psi_output='bogus'", ["bogus"]),
        ("plant_options.road={name='double_lane_change', change=-60.0, back=60.0}", ["change"]),
        ("plant_options.road={name='bogus'}", ["bogus"]),
        ("plant_options.nominal={tire='bogus'}", ["tire", "bogus"]),
    ],
    "uav-model-1": [
        ("controller.model=3", ["model"]), ("controller.reaching_rate=-2", ["reaching_rate"]),
        ("controller.boundary_layer=0", ["boundary_layer"]),
        ("controller.thrust={kp='x'}", ["kp"]), ("controller.thrust.bogus=1", ["bogus"]),
        ("observers.0.model=7", ["model"]),
        ("disturbances.0.W=[[0.0, 4.0]]", ["W"]), ("disturbances.0.w0=[1.0]", ["w0"]),
        ("disturbances.0.acts_on.mujoco={bogus=1.0}", ["bogus"]),
        ("disturbances.0.acts_on.nominal={bogus=1.0}", ["bogus"]),
        ("initial_state={airspeed=-100.0}", ["airspeed"]),
        ("metrics.disturbance_windows.d=[100.0, 200.0]", ["disturbance_windows"]),
        ("metrics.disturbance_windows.bogus=[0.0, 1.0]", ["bogus"]),
    ],
}

# A parameter fault appended to a shipped scenario (user TOML files; --set cannot append).
PARAMETER_FAULTS = [
    ("flexible-link-paper", 'element = "body"\ntarget = "link"\nfield = "mass"\nkind = "scale"\nfactor = -1.0',
     ["mass", "> 0"]),
    ("flexible-link-paper", 'element = "body"\ntarget = "link"\nfield = "mass"\nkind = "set"\nvalue = 0.0',
     ["mass", "> 0"]),
    ("flexible-link-paper", 'element = "joint"\ntarget = "bogus"\nfield = "damping"\nkind = "set"\nvalue = 1.0',
     ["bogus"]),
    ("flexible-link-paper", 'element = "dof"\ntarget = "link"\nfield = "damping"\nkind = "set"\nvalue = -1.0',
     ["damping", ">= 0"]),
    ("flexible-link-paper", 'element = "body"\ntarget = "link"\nfield = "inertia"\nkind = "scale"\nfactor = -2.0',
     ["inertia", "> 0"]),
    ("uav-model-1", 'element = "body"\ntarget = "bogus"\nfield = "mass"\nkind = "scale"\nfactor = 0.5',
     ["bogus"]),
    ("hydraulic-slider-combined", 'element = "hydraulic"\ntarget = "bogus"\nfield = "bogus"\nkind = "scale"\nfactor = 0.5',
     ["bogus"]),
]


def _runs():
    for name in SCENARIOS:
        for item, needles in TOP_LEVEL + SPECIFIC.get(name, []):
            if needles is not None:
                yield pytest.param(["run", name, "--set", item], [f"{name}.toml", *needles],
                                   id=f"run-{name}-{item[:60]}")
    for name, item, needles in (
        ("flexible-link-paper", "duration=1e7", ["duration"]),
        ("uav-model-1", "observers.0.model=9", ["model"]),
        ("car-4ws-faults-together-dry", "plant_options.road={name='straight', ds=1e-7}", ["ds"]),
    ):
        yield pytest.param(["design", name, "--set", item], [f"{name}.toml", *needles],
                           id=f"design-{name}-{item[:40]}")


CLI = [
    ([], ["command"]), (["frobnicate"], ["frobnicate"]), (["run"], ["name"]),
    (["run", "no-such-scenario"], ["no-such-scenario"]),
    (["run", "flexible-link-paper", "--plant", "real"], ["real"]),
    (["run", "flexible-link-paper", "--seed", "x"], ["'x'"]),
    (["run", "flexible-link-paper", "--seed", "1.5"], ["'1.5'"]),
    (["run", "flexible-link-paper", "--seed", "-1"], ["seed", "-1"]),
    (["run", "flexible-link-paper", "--seed", "99999999999999999999999"], ["seed"]),
    (["run", "flexible-link-paper", "--set"], ["--set"]),
    (["run", "flexible-link-paper", "--set", "duration"], ["KEY=VALUE", "duration"]),
    (["run", "flexible-link-paper", "--set", "=5"], ["KEY=VALUE"]),
    (["run", "flexible-link-paper", "--set", "faults.x.start=1"], ["faults.x"]),
    (["run", "flexible-link-paper", "--set", "duration.x=1"], ["duration"]),
    (["run", "flexible-link-paper", "--set", "name="], ["name"]),
    (["run", "flexible-link-paper", "--bogus"], ["--bogus"]),
    (["run", "flexible-link-paper", "--out", "/dev/null/x"], ["/dev/null/x"]),
    (["run", "flexible-link-paper", "--out", "{F}/a-file"], ["a-file"]),
    (["run", "flexible-link-paper", "--out", ""], ["--out"]),
    (["inspect"], ["file"]), (["inspect", "a.rrd", "b.rrd"], ["b.rrd"]),
    (["inspect", "{F}/missing.rrd"], ["missing.rrd"]), (["inspect", "{F}"], ["{F}"]),
    (["design", "flexible-link-paper", "--plant", "both"], ["both"]),
    (["design", "no-such-scenario"], ["no-such-scenario"]),
    (["design", "flexible-link-paper", "--set", "observers.0.kind='bogus'"], ["bogus"]),
    (["plot"], ["files"]), (["plot", "{F}/missing.npz"], ["missing.npz"]),
    (["plot", "{F}/good.npz", "--out", "{F}/a-file"], ["a-file"]),
    (["bench", "--duration", "x"], ["'x'"]),
    (["bench", "flexible-link-paper", "--duration", "1e300"], ["duration"]),
    (["bench", "flexible-link-paper", "--duration", "-1"], ["duration"]),
    (["bench", "flexible-link-paper", "--duration", "nan"], ["duration"]),
    (["bench", "flexible-link-paper", "--duration", "inf"], ["duration"]),
    (["bench", "flexible-link-paper", "--duration", "0"], ["duration"]),
    (["bench", "no-such-scenario"], ["no-such-scenario"]),
    (["bench", "flexible-link-paper", "--out", "/dev/null/x"], ["/dev/null/x"]),
]

# User TOML files: name -> (bytes, needles); written by the fixture.
TOML_FILES = {
    "latin1.toml": ('name = "x"\ndescription = "caf\u00e9"\n'.encode("latin-1"), ["latin1.toml", "UTF-8"]),
    "utf16.toml": ('name = "x"\n'.encode("utf-16"), ["utf16.toml", "UTF-8"]),
    "deep-array.toml": (("x = " + "[" * 5000 + "]" * 5000).encode(), ["deep-array.toml", "nested"]),
    "deep-table.toml": (("x = " + "{a=" * 5000 + "1" + "}" * 5000).encode(), ["deep-table.toml", "nested"]),
    "deep-headers.toml": (("[" + ".".join(["a"] * 3000) + "]\nx = 1\n").encode(), ["deep-headers.toml"]),
    "big.toml": (b"# " + b"x" * 1_100_000 + b"\n", ["big.toml", "1000000"]),
    "invalid.toml": (b"name = \n", ["invalid.toml", "TOML"]),
    "empty.toml": (b"", ["empty.toml", "name"]),
    "garbage.toml": (bytes(range(256)) * 4, ["garbage.toml"]),
    "missing-keys.toml": (b'name = "x"\n', ["missing-keys.toml", "description"]),
    "bom.toml": (b"\xef\xbb\xbfname = 1\n", ["bom.toml"]),
    "nul.toml": (b'name = "a\x00b"\n', ["nul.toml"]),
}


def _shipped(name: str) -> str:
    from mjfault.config import scenario_path

    return scenario_path(name).read_text()


def _meta_variants(meta: dict) -> dict[str, tuple[object, list[str]]]:
    """Forged run descriptions: what each does to the meta, and what the error must name."""
    def without(key):
        return {k: v for k, v in meta.items() if k != key}

    def with_(**kw):
        return {**meta, **kw}

    out = {f"no-{k}": (without(k), [repr(k)]) for k in
           ("n", "control_dt", "scenario", "state_names", "channels", "seed", "plant", "status",
            "physics_dt", "metrics_config", "output_names", "input_names", "physics_steps")}
    out.update({
        "n-huge": (with_(n=10**12), ["'n'"]), "n-negative": (with_(n=-1), ["'n'"]),
        "n-string": (with_(n="5"), ["'n'"]), "n-float": (with_(n=5.5), ["'n'"]),
        "n-bool": (with_(n=True), ["'n'"]),
        "state-names-int": (with_(state_names=5), ["'state_names'"]),
        "state-names-ints": (with_(state_names=[1, 2]), ["'state_names'"]),
        "state-names-dup": (with_(state_names=["a", "a"]), ["'state_names'"]),
        "state-names-many": (with_(state_names=[f"s{i}" for i in range(20000)]), ["'state_names'"]),
        "control-dt-zero": (with_(control_dt=0), ["'control_dt'"]),
        "control-dt-negative": (with_(control_dt=-1e-3), ["'control_dt'"]),
        "physics-dt-string": (with_(physics_dt="x"), ["'physics_dt'"]),
        "seed-negative": (with_(seed=-1), ["'seed'"]),
        "status-int": (with_(status=5), ["'status'"]),
        "metrics-config-int": (with_(metrics_config=5), ["'metrics_config'"]),
        "metrics-config-bad": (with_(metrics_config={"window": "x"}), ["metrics", "window"]),
        "channels-bogus-group": (with_(channels={"bogus": []}), ["'channels'"]),
        "channels-no-slash": (with_(channels={**meta["channels"], "faults_est": ["noslash"]}),
                              ["faults_est"]),
        "channels-int": (with_(channels={**meta["channels"], "residuals": 5}), ["residuals"]),
        "format-version": (with_(format_version=99), ["format_version"]),
        "format": (with_(format="other"), ["/meta"]),
        "meta-list": ([1, 2, 3], ["/meta"]),
        "run-id-int": (with_(run_id=5), ["run_id"]),
        "wall-time-nan": (with_(wall_time_s="nan"), ["wall_time_s"]),
    })
    return out


@pytest.fixture(scope="module")
def corpus_dir(tmp_path_factory):
    """A folder of bad files, and a good run (0.2 s) to damage and forge them from."""
    d = tmp_path_factory.mktemp("bad-inputs")
    (d / "a-file").write_text("not a folder\n")
    scenario = load_scenario("flexible-link-healthy", duration=0.2)
    _, _, paths, error = run_and_write(scenario, "nominal", d, 0)
    assert error is None
    (d / "good.rrd").write_bytes(paths["rrd"].read_bytes())
    (d / "good.npz").write_bytes(paths["npz"].read_bytes())
    for name, (data, _) in TOML_FILES.items():
        (d / name).write_bytes(data)
    (d / "dir.toml").mkdir()
    shipped = _shipped("flexible-link-paper")
    (d / "hidden-name.toml").write_text(shipped.replace('name = "flexible-link-paper"', 'name = ""'))
    (d / "bad-xml.xml").write_text("<mujoco><worldbody><body><bogus/></body></worldbody></mujoco>\n")
    (d / "bad-xml.toml").write_text(shipped.replace(
        "\n[controller]", f'\n[plant_options]\nmujoco = {{ xml_path = "{d / "bad-xml.xml"}" }}\n\n[controller]', 1))
    for i, (name, body, _) in enumerate(PARAMETER_FAULTS):
        (d / f"param-{i}.toml").write_text(
            _shipped(name).replace("\n[metrics]", f'\n[[faults]]\nname = "p"\nport = "parameter"\n'
                                   f'{body}\n\n[metrics]', 1))

    good_rrd = paths["rrd"].read_bytes()
    size = len(good_rrd)
    (d / "empty.rrd").write_bytes(b"")
    (d / "garbage.rrd").write_bytes(bytes(range(256)) * 64)
    for i, frac in enumerate((0.0005, 0.1, 0.5, 0.9, 0.999)):
        (d / f"truncated-{i}.rrd").write_bytes(good_rrd[: int(frac * size)])

    from mjfault.record import read_npz

    meta = json.loads(str(np.load(paths["npz"])["meta"][()]))
    for key, (forged, _) in _meta_variants(meta).items():
        _forge_rrd(d / f"meta-{key}.rrd", json.dumps(forged))
        _forge_npz(d / f"meta-{key}.npz", paths["npz"], meta=np.array(json.dumps(forged)))
    _forge_rrd(d / "meta-not-json.rrd", "{not json")
    _forge_npz(d / "meta-not-json.npz", paths["npz"], meta=np.array("{not json"))
    _forge_rrd(d / "meta-deep.rrd", "[" * 100000 + "]" * 100000)
    _forge_rrd(d / "no-meta.rrd", None)

    good_npz = paths["npz"].read_bytes()
    n = read_npz(paths["npz"]).n
    (d / "empty.npz").write_bytes(b"")
    (d / "garbage.npz").write_bytes(bytes(range(256)) * 64)
    (d / "truncated.npz").write_bytes(good_npz[: len(good_npz) // 2])
    with zipfile.ZipFile(paths["npz"]) as z:  # flip bytes inside the stored 'state' member
        info = z.getinfo("state.npy")
    damaged = bytearray(good_npz)
    at = info.header_offset + 30 + len(info.filename) + 200
    damaged[at:at + 8] = bytes(b ^ 0xFF for b in damaged[at:at + 8])
    (d / "crc.npz").write_bytes(bytes(damaged))
    _forge_npz(d / "no-state.npz", paths["npz"], drop="state")
    _forge_npz(d / "no-meta.npz", paths["npz"], drop="meta")
    _forge_npz(d / "no-t.npz", paths["npz"], drop="t")
    _forge_npz(d / "short-state.npz", paths["npz"], state=np.zeros((n - 1, 4)))
    _forge_npz(d / "empty-state.npz", paths["npz"], state=np.zeros((0, 4)))
    _forge_npz(d / "string-state.npz", paths["npz"], state=np.full((n, 4), "x"))
    _forge_npz(d / "short-t.npz", paths["npz"], t=np.zeros(1))
    _forge_npz(d / "object-state.npz", paths["npz"], state=np.array([None] * n, dtype=object))
    return d


def _forge_rrd(path: Path, meta_text: str | None) -> None:
    import rerun as rr

    rec = rr.RecordingStream("mjfault", recording_id="forged")
    with rec:
        rec.save(path)
        if meta_text is not None:
            rec.log("/meta", rr.TextDocument(meta_text), static=True)
        rec.log("/plant/state/theta_m", rr.Scalars(1.0))
    rec.disconnect()


def _forge_npz(path: Path, source: Path, drop: str | None = None, **replace) -> None:
    with np.load(source) as z:
        arrays = {k: z[k] for k in z.files if k != drop}
    arrays.update(replace)
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def _file_cases():
    for name, (_, needles) in TOML_FILES.items():
        yield pytest.param(["run", "{F}/" + name], needles, id=f"toml-{name}")
    yield pytest.param(["run", "{F}/dir.toml"], ["dir.toml"], id="toml-dir")
    yield pytest.param(["run", "{F}/hidden-name.toml"], ["hidden-name.toml", "name"], id="toml-hidden-name")
    yield pytest.param(["run", "{F}/bad-xml.toml"], ["bad-xml.toml", "xml_path", "bad-xml.xml"],
                       id="toml-bad-xml")
    yield pytest.param(["run", "{F}/bad-xml.toml", "--plant", "nominal"],
                       ["bad-xml.toml", "xml_path"], id="toml-bad-xml-nominal")
    for i, (_, _, needles) in enumerate(PARAMETER_FAULTS):
        yield pytest.param(["run", f"{{F}}/param-{i}.toml"], [f"param-{i}.toml", *needles],
                           id=f"toml-param-{i}")
    # (flipped bytes that land in sample values decode as other values: the fuzz test of
    # test_untrusted_files.py holds those to "exit 0 or one line", not to exit 2)
    rrds = ["empty", "garbage"] + [f"truncated-{i}" for i in range(5)]
    for stem in rrds:
        yield pytest.param(["inspect", f"{{F}}/{stem}.rrd"], [f"{stem}.rrd"], id=f"inspect-{stem}")
    yield pytest.param(["inspect", "{F}/good.npz"], ["good.npz"], id="inspect-npz")
    yield pytest.param(["plot", "{F}/good.rrd"], ["good.rrd"], id="plot-rrd")
    for key, (_, needles) in _meta_variants(_SAMPLE_META).items():
        yield pytest.param(["inspect", f"{{F}}/meta-{key}.rrd"], [f"meta-{key}.rrd", *needles],
                           id=f"inspect-meta-{key}")
        if key != "metrics-config-bad":  # plot does not read the metrics configuration
            yield pytest.param(["plot", f"{{F}}/meta-{key}.npz"], [f"meta-{key}.npz", *needles],
                               id=f"plot-meta-{key}")
        yield pytest.param(["inspect", "--json", f"{{F}}/meta-{key}.rrd"], [f"meta-{key}.rrd", *needles],
                           id=f"inspect-json-meta-{key}")
    for stem, needles in (("meta-not-json", ["JSON"]), ("meta-deep", []), ("no-meta", ["/meta"])):
        yield pytest.param(["inspect", f"{{F}}/{stem}.rrd"], [f"{stem}.rrd", *needles], id=f"inspect-{stem}")
    yield pytest.param(["plot", "{F}/meta-not-json.npz"], ["meta-not-json.npz", "JSON"], id="plot-meta-not-json")
    for stem, needles in (("empty", []), ("garbage", []), ("truncated", []), ("crc", ["state"]),
                          ("no-state", ["'state'"]),
                          ("no-meta", ["meta"]), ("no-t", ["'t'"]), ("short-state", ["'state'"]),
                          ("empty-state", ["'state'"]), ("string-state", ["'state'"]),
                          ("short-t", ["'t'"]), ("object-state", ["'state'"])):
        yield pytest.param(["plot", f"{{F}}/{stem}.npz"], [f"{stem}.npz", *needles], id=f"plot-{stem}")
        yield pytest.param(["plot", "{F}/good.npz", f"{{F}}/{stem}.npz"], [f"{stem}.npz", *needles],
                           id=f"plot-good-and-{stem}")


# The meta keys of a run, for the parametrisation (the values are forged in the fixture).
_SAMPLE_META = {"channels": {}}
_CASES = (
    [pytest.param(argv, needles, id="cli-" + "-".join(argv)[:60]) for argv, needles in CLI]
    + list(_runs()) + list(_file_cases())
)


@pytest.fixture
def no_run(monkeypatch):
    """A run that would start is a defect of the corpus' cases: fail it fast and visibly."""
    from mjfault.sim import runner

    def refuse(self):
        raise AssertionError("accepted: a run was about to start")

    monkeypatch.setattr(runner.Session, "reset", refuse)


OUTCOMES: dict[str, str] = {}


@pytest.mark.parametrize("argv, needles", _CASES)
def test_bad_input(argv, needles, corpus_dir, tmp_path, capsys, no_run, request):
    out = tmp_path / "out"
    argv = [a.replace("{F}", str(corpus_dir)) for a in argv]
    if argv[:1] == ["run"] and "--out" not in argv:
        argv += ["--out", str(out)]
    if argv[:1] == ["plot"] and "--out" not in argv:
        argv += ["--out", str(out)]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    err = capsys.readouterr().err
    needles = [n.replace("{F}", str(corpus_dir)) for n in needles]
    outcome = ("traceback" if "Traceback" in err or code not in (0, 1, 2)
               else "accepted" if code != 2
               else "unclear" if not all(n in err for n in needles)
               else "ok")
    OUTCOMES[request.node.callspec.id] = outcome
    assert code == 2, err
    assert err.endswith("\n") and err.count("\n") == 1 and err.startswith("mjfault"), err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, (needle, err)
    if out.exists():  # nothing of a run was written
        assert sorted(p.name for p in out.iterdir()) == [], list(out.iterdir())


def test_corpus_counts():
    """The issue's "Must show": at least 300 bad inputs, and the counts of the note."""
    assert len(_CASES) >= 300, len(_CASES)
    if len(OUTCOMES) == len(_CASES):  # the whole corpus ran in this session
        counts = {k: sum(v == k for v in OUTCOMES.values()) for k in ("traceback", "accepted", "unclear")}
        print(f"corpus: {len(_CASES)} bad inputs; {counts}")
        assert counts == {"traceback": 0, "accepted": 0, "unclear": 0}
