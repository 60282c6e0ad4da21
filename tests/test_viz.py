"""The Rerun recording, read back: entity paths, time points, P(t) equal to the replay."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from smarla_logs.corpus import load_corpus
from smarla_logs.monitors.smarla import SafetyMonitor

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"


def smarla(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "smarla_logs.cli", *args],
        capture_output=True,
        text=True,
        timeout=600,
    )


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
    SafetyMonitor.fit(load_corpus([SAMPLES / "cartpole" / "train"]), d=1.98, n_trees=40).save(path)
    return path


@pytest.mark.slow
def test_viz_picks_the_papers_roles_and_logs_the_replay(tmp_path, cartpole_monitor) -> None:
    out = tmp_path / "cartpole.rrd"
    result = smarla(
        "viz",
        str(cartpole_monitor),
        str(SAMPLES / "cartpole" / "test"),
        "--out",
        str(out),
        "--pictures",
        str(tmp_path / "png"),
    )
    assert result.returncode == 0, result.stderr
    entities = read_rrd(out)
    roots = sorted({path.split("/")[1] for path in entities if path.startswith("/episode_")})
    monitor = SafetyMonitor.load(cartpole_monitor)
    test = load_corpus([SAMPLES / "cartpole" / "test"])
    curves = monitor.risk_curves(test)
    # The episodes are the replay's: a caught unsafe one, a false positive when the monitor
    # made one, and a quiet safe one.
    from smarla_logs.replay import pick_examples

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
    result = smarla(
        "viz",
        str(cartpole_monitor),
        str(SAMPLES / "cartpole" / "test"),
        "--episode",
        "1000003",
        "--out",
        str(out),
    )
    assert result.returncode == 0, result.stderr
    assert {p.split("/")[1] for p in read_rrd(out) if p.startswith("/episode_")} == {
        "episode_1000003"
    }
    result = smarla(
        "viz",
        str(cartpole_monitor),
        str(SAMPLES / "cartpole" / "test"),
        "--episode",
        "42",
        "--out",
        str(out),
    )
    assert result.returncode == 1 and "episode 42 is not in the given logs" in result.stderr


@pytest.mark.slow
def test_highway_scene_has_every_vehicle(tmp_path) -> None:
    train = load_corpus([SAMPLES / "highway" / "train"])
    monitor = tmp_path / "highway.npz"
    SafetyMonitor.fit(train, d=0.5, n_trees=20).save(monitor)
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
