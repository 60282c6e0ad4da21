"""The Rerun recording, read back: entity paths, time points, P(t) equal to the replay."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from cli_run import run_cli, run_process
from repo_paths import SAMPLES
from rerun.chunk import RrdReader

from smarla_logs.corpus import load_corpus
from smarla_logs.monitors.smarla.model import SafetyMonitor


def smarla(*args) -> subprocess.CompletedProcess:
    """`smarla ARGS` through the entry point in this process (cli_run.py)."""
    return run_cli(args, Path(__file__).resolve().parent)


def viz_cartpole_test(monitor: Path, *options: str) -> subprocess.CompletedProcess:
    """`smarla viz MONITOR sample_logs/cartpole/test OPTIONS`."""
    return smarla("viz", str(monitor), str(SAMPLES / "cartpole" / "test"), *options)


def read_rrd(path: Path) -> dict[str, list]:
    """entity path -> list of record batches."""
    found: dict[str, list] = {}
    for chunk in RrdReader(path).stream():
        found.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return found


def scalars(batches: list) -> tuple[np.ndarray, np.ndarray]:
    for batch in batches:
        if "Scalars:scalars" in batch.schema.names:
            t = np.array(batch.column("t").to_pylist())
            values = np.array([row[0] for row in batch.column("Scalars:scalars").to_pylist()])
            return t, values
    raise AssertionError("no scalars")


@pytest.fixture(scope="module")
def cartpole_monitor(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("monitor") / "cartpole.npz"
    SafetyMonitor.fit(load_corpus([SAMPLES / "cartpole" / "train"]), d=1.98, trees=40).save(path)
    return path


@pytest.mark.slow
def test_viz_picks_the_papers_roles_and_logs_the_replay(tmp_path, cartpole_monitor) -> None:
    out = tmp_path / "cartpole.rrd"
    result = viz_cartpole_test(
        cartpole_monitor, "--out", str(out), "--pictures", str(tmp_path / "png")
    )
    assert result.returncode == 0, result.stderr
    entities = read_rrd(out)
    roots = sorted({path.split("/")[1] for path in entities if path.startswith("/episode_")})
    monitor = SafetyMonitor.load(cartpole_monitor)
    test = load_corpus([SAMPLES / "cartpole" / "test"])
    curves = monitor.risk_curves(test)
    # The episodes are the replay's: a caught unsafe one, a false positive when the monitor
    # made one, and a quiet safe one.
    from smarla_logs.scoring import pick_examples

    indices, roles = pick_examples(test, curves, monitor.rule)
    assert {"unsafe", "safe"} <= set(roles)
    assert roots == sorted(f"episode_{test.episode_id[i]}" for i in indices)
    for role in roles:
        assert f"({role})" in result.stdout
    position = {int(e): i for i, e in enumerate(test.episode_id)}
    for root in roots:
        episode = position[int(root.removeprefix("episode_"))]
        part = test.episode_slice(episode)
        for series, expected in (("p", curves.p), ("up", curves.up), ("low", curves.low)):
            t, values = scalars(entities[f"/{root}/risk/{series}"])
            assert t.tolist() == list(range(part.stop - part.start))
            np.testing.assert_allclose(values, expected[part], atol=1e-12)
        for needed in (
            "decision",
            "info",
            "scene/dynamic/boxes",
            "scene/static/lines",
            "q/push_left",
            "state/cart_position",
            "risk/threshold",
        ):
            assert f"/{root}/{needed}" in entities, needed
    (properties,) = entities["/__properties/smarla"]
    assert properties.column("monitor_file").to_pylist()[0] == [str(cartpole_monitor)]
    assert len(list((tmp_path / "png").glob("*.png"))) == len(roles)


@pytest.mark.slow
def test_viz_named_episode_and_unknown_one(tmp_path, cartpole_monitor) -> None:
    out = tmp_path / "one.rrd"
    result = viz_cartpole_test(cartpole_monitor, "--episode", "1000003", "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert {p.split("/")[1] for p in read_rrd(out) if p.startswith("/episode_")} == {
        "episode_1000003"
    }
    result = viz_cartpole_test(cartpole_monitor, "--episode", "42", "--out", str(out) + "2.rrd")
    assert result.returncode == 1 and "episode 42 is not in the given logs" in result.stderr


@pytest.mark.slow
def test_highway_scene_has_every_vehicle(tmp_path) -> None:
    train = load_corpus([SAMPLES / "highway" / "train"])
    monitor = tmp_path / "highway.npz"
    SafetyMonitor.fit(train, d=0.5, trees=20).save(monitor)
    out = tmp_path / "highway.rrd"
    result = smarla("viz", str(monitor), str(SAMPLES / "highway" / "test"), "--out", str(out))
    assert result.returncode == 0, result.stderr
    entities = read_rrd(out)
    boxes = [
        b
        for path, batches in entities.items()
        if path.endswith("scene/dynamic/boxes")
        for b in batches
    ]
    per_step = [len(row) for batch in boxes for row in batch.column("Boxes2D:centers").to_pylist()]
    assert per_step and min(per_step) >= 2  # the ego vehicle and at least one other


# -- what a recording shows for the model it describes (fast: hand-made curves) ---------------
def _curves(corpus, *, band: bool, crossing: dict[int, int]):
    """Risk curves of `corpus`: P rising to 0.9 at the step `crossing` gives per episode index
    (elsewhere 0.1); with `band`, Low/Up 0.05 either side, else Low = P = Up (the hybrid)."""
    from smarla_logs.monitors import RiskCurves

    p = np.full(corpus.n_steps, 0.1)
    for index, step in crossing.items():
        p[corpus.offsets[index] + step : corpus.offsets[index + 1]] = 0.9
    half = 0.05 if band else 0.0
    steps = np.concatenate([np.arange(n) for n in corpus.lengths])
    return RiskCurves(
        episode_index=corpus.step_episode,
        t=steps,
        p=p,
        sigma=np.full_like(p, half),
        low=p - half,
        up=p + half,
        unseen=np.zeros(corpus.n_steps, dtype=int),
        extra={"combined": p.copy()},
    )


def _record(tmp_path, *, band: bool, statistic: str, abstract_states: bool):
    from synthetic import write_log

    from smarla_logs.monitors import AlarmRule
    from smarla_logs.viz.episodes import episode_views
    from smarla_logs.viz.recording import write_recording

    logs = write_log(tmp_path / "l.mcap", [(1, 11, True), (2, 30, False), (3, 30, False)])
    corpus = load_corpus([logs])
    curves = _curves(corpus, band=band, crossing={0: 7, 1: 19})
    rule = AlarmRule(
        "calibrated",
        statistic,
        0.5,
        false_alarm_rate=0.05,
        calibration_episodes=40,
        calibration_safe=30,
    )
    views = episode_views(
        corpus,
        curves,
        [1, 0, 2],
        ["false positive", "unsafe", "safe"],
        rule=rule,
        abstract_states=abstract_states,
    )
    out = tmp_path / "x.rrd"
    write_recording(out, "synthetic", views, rule, corpus=corpus, monitor_file="m.npz")
    return out, views, rule


def _blueprint_rows(path: Path) -> dict[str, list[dict]]:
    reader = RrdReader(path)
    (store,) = reader.blueprints()
    rows: dict[str, list[dict]] = {}
    for chunk in reader.stream(store=store):
        rows.setdefault(chunk.entity_path, []).extend(chunk.to_record_batch().to_pylist())
    return rows


def _card(entities) -> str:
    (batch,) = entities
    return batch.column("TextDocument:text").to_pylist()[0][0]


def test_hybrid_recording_has_no_band_no_abstract_states_and_one_rule_statistic(tmp_path):
    out, views, rule = _record(tmp_path, band=False, statistic="combined", abstract_states=False)
    entities = read_rrd(out)
    assert "/episode_1/risk/p" in entities and "/episode_1/rule/combined" in entities
    assert not [path for path in entities if path.endswith(("risk/low", "risk/up"))]
    card = _card(entities["/episode_1/info"])
    assert "unseen abstract states" not in card
    assert "combined > 0.5000" in card and "t=7" in card
    assert "upper" not in card and "probability" not in card and "lower" not in card
    assert "no alarm" in _card(entities["/episode_3/info"])
    assert views[1].alarm == 7 and views[0].alarm == 19 and views[2].alarm is None


def test_smarla_recording_keeps_the_band_and_lists_the_other_criteria(tmp_path):
    out, views, _ = _record(tmp_path, band=True, statistic="upper", abstract_states=True)
    entities = read_rrd(out)
    for series in ("p", "low", "up", "threshold"):
        assert f"/episode_1/risk/{series}" in entities
    card = _card(entities["/episode_1/info"])
    assert "unseen abstract states: 0" in card and "probability: t=7" in card
    assert list(views[1].first_alarm) == ["upper", "probability", "lower"]


def test_decision_lane_ends_where_its_episode_ends(tmp_path):
    out, _, _ = _record(tmp_path, band=False, statistic="combined", abstract_states=False)
    entities = read_rrd(out)
    for episode, length in ((1, 11), (2, 30)):
        changes = [
            (t, state[0])
            for batch in entities[f"/episode_{episode}/decision"]
            if "StateChange:state" in batch.schema.names
            for t, state in zip(
                batch.column("t").to_pylist(),
                batch.column("StateChange:state").to_pylist(),
                strict=True,
            )
        ]
        assert max(changes) == (length, "")  # the reset, at the step after its last
        assert ("alarm" in [s for _, s in changes]) and all(t <= length for t, _ in changes)


def test_recording_opens_on_the_caught_episode_around_its_alarm(tmp_path):
    out, views, _ = _record(tmp_path, band=False, statistic="combined", abstract_states=False)
    rows = _blueprint_rows(out)
    selection = [
        row["TimePanelBlueprint:time_selection"]
        for row in rows["/time_panel"]
        if row.get("TimePanelBlueprint:time_selection")
    ]
    # The unsafe episode (second in the views) alarms at t=7 of 11: the steps around it.
    assert selection == [[{"min": 4, "max": 10}]]
    tabs = [r for rows_ in rows.values() for r in rows_ if r.get("ContainerBlueprint:active_tab")]
    assert tabs, "no active tab set"


def test_a_large_grouped_state_is_split_by_group_the_first_alone() -> None:
    from smarla_logs.viz.state_groups import first_group, state_paths

    fields = [f"v{i}_{f}" for i in range(5) for f in ("presence", "x", "y", "vx", "vy")]
    paths = state_paths(fields)
    assert paths[:5] == ["v0/presence", "v0/x", "v0/y", "v0/vx", "v0/vy"]
    assert paths[5] == "others/v1/presence" and paths[-1] == "others/v4/vy"
    assert first_group(paths) == "v0"
    cartpole = ["cart_position", "cart_velocity", "pole_angle", "pole_angular_velocity"]
    assert state_paths(cartpole) == cartpole and first_group(cartpole) is None
    uneven = [f"v{i}_x" for i in range(9)] + ["v0_y"]
    assert state_paths(uneven) == uneven  # not repeats of one group: left flat


@pytest.fixture(scope="module")
def small_monitor(tmp_path_factory):
    from synthetic import write_log

    from smarla_logs.monitors.smarla.model import SafetyMonitor

    folder = tmp_path_factory.mktemp("small")
    logs = write_log(folder / "l.mcap", [(i, 6, i % 3 == 0) for i in range(24)])
    monitor = folder / "m.npz"
    SafetyMonitor.fit(load_corpus([logs]), d=5.0, trees=3).save(monitor)
    return monitor, logs


# No Vulkan driver and no usable GL context: what a machine without a graphics stack gives the
# viewer (it then panics on "Failed to get render context" or "No graphics adapter").
NO_GRAPHICS = {"VK_ICD_FILENAMES": "/nonexistent.json", "VK_DRIVER_FILES": "/nonexistent.json"}


def test_screenshot_without_graphics_is_one_line_and_binds_localhost(
    tmp_path, small_monitor, monkeypatch
) -> None:
    """Where the viewer finds no graphics adapter it panics: the user reads one line saying
    what to install, never the panic; the viewer listens on 127.0.0.1."""
    from smarla_logs.viz.viewer import viewer_command

    for headless in (True, False):
        command = viewer_command(9999, headless=headless)
        assert command[command.index("--bind") + 1] == "127.0.0.1"
    monitor, logs = small_monitor
    for name, value in NO_GRAPHICS.items():
        monkeypatch.setenv(name, value)
    monkeypatch.setenv("LIBGL_ALWAYS_SOFTWARE", "0")
    # A process of its own: the viewer's output, were it let through, would be on its stderr.
    result = run_process(
        ["viz", monitor, logs, "--out", tmp_path / "x.rrd", "--screenshot", tmp_path / "s.png"]
    )
    if result.returncode == 0:
        pytest.skip("the viewer found a graphics adapter even so (a GPU's GL driver)")
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "mesa-vulkan-drivers" in lines[0] and "panicked" not in result.stderr
    assert "stack backtrace" not in result.stderr + result.stdout


def _graphics() -> bool:
    """A headless viewer can paint here (a GPU, or Mesa's lavapipe)."""
    import shutil
    import tempfile

    from smarla_logs.viz.viewer import free_port, start_viewer, stop

    if shutil.which("rerun") is None:
        return False
    with tempfile.TemporaryFile() as stderr:
        process = start_viewer(free_port(), stderr, headless=True)
        import time

        time.sleep(2.0)  # a viewer without an adapter panics within its first frame
        alive = process.poll() is None
        stop(process)
    return alive


def test_viewer_opens_at_the_alarm_and_screenshots(tmp_path, small_monitor) -> None:
    """Where a viewer can run: `open_at` (viz --open) leaves its cursor at the step asked for,
    on 127.0.0.1; `--screenshot` writes a PNG."""
    if not _graphics():
        pytest.skip("no graphics stack for the Rerun viewer here")
    from smarla_logs.viz.viewer import client, open_at, stop

    monitor, logs = small_monitor
    out = tmp_path / "x.rrd"
    shot = tmp_path / "s.png"
    result = smarla("viz", monitor, logs, "--out", out, "--screenshot", shot)
    assert result.returncode == 0, result.stderr
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    process, port = open_at(out, "t", 3, headless=True)
    try:
        (recording,) = client(port).get_state().recordings
        assert recording.current_time == 3
    finally:
        stop(process)


@pytest.mark.slow
def test_hybrid_highway_recording_end_to_end(tmp_path) -> None:
    """The default (hybrid) monitor on Highway's samples: the printed lines name each alarm's
    step or "no alarm" (never None); the recording has no band, the ego vehicle's
    state apart from the others', and passes `rerun rrd verify`."""
    import shutil

    monitor = tmp_path / "hw.npz"
    fitted = smarla("train", str(SAMPLES / "highway" / "train"), "--out", str(monitor), "-q")
    assert fitted.returncode == 0, fitted.stderr
    out = tmp_path / "hw.rrd"
    result = smarla("viz", str(monitor), str(SAMPLES / "highway" / "test"), "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert "None" not in result.stdout
    lines = [line for line in result.stdout.splitlines() if line.startswith("episode ")]
    assert lines and all("first alarm at t=" in line or "no alarm" in line for line in lines)
    entities = read_rrd(out)
    roots = {path.split("/")[1] for path in entities if path.startswith("/episode_")}
    for root in roots:
        assert f"/{root}/state/v0/x" in entities and f"/{root}/state/others/v4/vy" in entities
        if f"/{root}/risk/low" in entities:  # only a model with a band draws one
            _, low = scalars(entities[f"/{root}/risk/low"])
            _, up = scalars(entities[f"/{root}/risk/up"])
            assert np.any(low != up)
    rerun = shutil.which("rerun")
    if rerun is not None:
        verified = subprocess.run(
            [rerun, "rrd", "verify", str(out)], capture_output=True, text=True
        )
        assert verified.returncode == 0, verified.stderr[-2000:]


def test_open_without_a_desktop_is_one_line(tmp_path, small_monitor, monkeypatch) -> None:
    monitor, logs = small_monitor
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result = smarla("viz", monitor, logs, "--out", tmp_path / "x.rrd", "--open")
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        f"error: {tmp_path / 'x.rrd'}: no desktop to open a viewer on (neither DISPLAY nor "
        "WAYLAND_DISPLAY is set); copy the file to a machine with one and run `rerun x.rrd`"
    ]
    assert (tmp_path / "x.rrd").is_file()  # the recording is written all the same


# -- what each panel says, and where the viewer can be reached ----------------------------------
def test_the_lane_keeps_the_first_alarm_and_the_card_says_when(tmp_path):
    """A statistic that crosses at t=7 and dips below the threshold after: the lane stays
    alarm to the episode's end, as decisions.csv's first alarm does; the card gives the steps
    and the share left, and defines the statistic it was given."""
    from synthetic import write_log

    from smarla_logs.monitors import AlarmRule
    from smarla_logs.viz.episodes import episode_views
    from smarla_logs.viz.recording import episode_card

    corpus = load_corpus([write_log(tmp_path / "l.mcap", [(1, 11, True), (2, 30, False)])])
    curves = _curves(corpus, band=False, crossing={0: 7})
    curves.extra["combined"][corpus.offsets[0] + 9] = 0.1  # below the threshold again at t=9
    rule = AlarmRule("calibrated", "combined", 0.5, false_alarm_rate=0.05,
                     calibration_episodes=40, calibration_safe=30)  # fmt: skip
    view, safe = episode_views(corpus, curves, [0, 1], ["unsafe", "safe"], rule=rule)
    assert not rule.fires(view.score[9])  # the dip is real
    assert view.lane(rule) == ["safe"] * 7 + ["alarm"] * 4
    assert safe.lane(rule) == ["safe"] * 30
    card = episode_card(view, rule, "the mean of two ranks")
    assert "t=7, 3 steps before its end (27.3% of the episode left)" in card
    assert "the rule reads `combined`: the mean of two ranks" in card


def test_every_panel_shows_its_threshold_inside_its_range(tmp_path):
    out, views, rule = _record(tmp_path, band=False, statistic="combined", abstract_states=False)
    rows = _blueprint_rows(out)
    ranges = [
        row["ScalarAxis:range"][0]
        for path, found in rows.items()
        if path.endswith("/ScalarAxis")
        for row in found
        if row.get("ScalarAxis:range")
    ]
    assert len(ranges) == 2 * len(views)  # P's plot and the rule's, per episode
    for low, high in ranges:
        margin = 0.05 * (high - low)
        assert low + margin < rule.threshold < high - margin  # never at an edge
    names = [
        row["ViewBlueprint:display_name"][0]
        for found in rows.values()
        for row in found
        if row.get("ViewBlueprint:display_name")
    ]
    assert names.count("combined, the rule's statistic (y), by step t, with its threshold") == 3
    assert "violation probability P(t) (y), by step t" in names  # P's plot: its axes named


def test_a_picture_draws_the_rules_statistic_its_threshold_and_an_equal_scene(tmp_path):
    from smarla_logs.viz.render import episode_figure

    _, views, rule = _record(tmp_path, band=False, statistic="combined", abstract_states=False)
    for view in views:
        figure = episode_figure("synthetic", view, view.alarm or 0, rule=rule)
        scene, risk = figure.axes
        assert scene.get_aspect() == 1.0
        drawn = {line.get_label(): line for line in risk.get_lines()}
        statistic = drawn["combined (the rule's)"]
        assert np.array_equal(statistic.get_ydata(), view.score)
        assert set(drawn["threshold"].get_ydata()) == {rule.threshold}
        low, high = risk.get_ylim()
        assert low < rule.threshold < high and low <= view.score.min() and high >= view.score.max()
        alarm = [label for label in drawn if label.startswith("first alarm")]
        assert alarm == ([] if view.alarm is None else [f"first alarm (t={view.alarm})"])


@pytest.mark.slow  # starts the rerun binary
def test_web_serves_the_viewer_and_the_recording_on_localhost_only(tmp_path) -> None:
    import shutil
    import urllib.error
    import urllib.request
    from urllib.parse import unquote

    from smarla_logs.viz.web import serve_web

    if shutil.which("rerun") is None:
        pytest.skip("no rerun binary")
    out, _, _ = _record(tmp_path, band=False, statistic="combined", abstract_states=False)
    served = serve_web(out)
    try:
        assert served.url.startswith("http://127.0.0.1:")
        assert served.server.server_address[0] == "127.0.0.1"
        with urllib.request.urlopen(served.url, timeout=30) as page:
            assert page.status == 200 and b"rerun" in page.read().lower()
        recording = unquote(served.url.split("?url=", 1)[1])
        with urllib.request.urlopen(recording, timeout=30) as data:
            assert data.read() == out.read_bytes()
            assert data.headers["Access-Control-Allow-Origin"] == "*"
        other = recording.rsplit("/", 1)[0] + "/l.mcap"  # nothing else of the folder
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(other, timeout=30)
        assert f"ssh -L {served.web_port}:127.0.0.1:{served.web_port}" in served.ssh_forward()
    finally:
        served.close()
    assert served.process.poll() is not None
