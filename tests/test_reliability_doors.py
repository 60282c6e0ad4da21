"""The fault suite of the doors opened after the log reader: `smarla annotate`, `smarla import
minari` and `smarla export minari`, and the agent zips they load. Inputs are damaged or forged
as an adversarial user would (generated from fixed seeds), given to the commands themselves;
each test counts its outcomes into its row of docs/reliability.md's doors table
(tests/fault_doc.py). Every outcome is checked: a refusal is exit 1 and one line with nothing
written; a kept input's output holds exactly what the input held, and a damaged source's loss
is in the exit code (as `inspect --check` gives the source) and the output's provenance."""

from __future__ import annotations

import base64
import contextlib
import hashlib
import io
import json
import pickle
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
import urllib.parse
import zipfile
from pathlib import Path

import numpy as np
import pytest
from cli_run import run_cli
from fault_doc import document_count
from mounts import mounted
from synthetic import record_spans, write_log

from smarla_logs.corpus import load_corpus
from smarla_logs.logformat import read_log

TESTS = Path(__file__).resolve().parent
AGENTS = TESTS.parent / "recorders" / "shipped_agents"
EPISODES = [(100 + i, 4 + (i % 5), i % 3 == 0) for i in range(12)]
COLUMNS = ("states", "actions", "rewards", "episode_id", "seed", "unsafe", "termination")


# -- shared -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    """A 12-episode log of 4-number states and 2 actions, many chunks (so damage can keep
    some episodes)."""
    path = tmp_path_factory.mktemp("source") / "source.mcap"
    write_log(path, EPISODES, state_dim=4)
    _, _, report = read_log(path)
    assert report.intact and report.episodes == 12
    return path


def one_line_error(result) -> bool:
    lines = result.stderr.strip().splitlines()
    errors = [line for line in lines if line.startswith("error: ")]
    return (
        result.returncode == 1
        and len(errors) == 1
        and "internal error" not in result.stderr
        and "Traceback" not in result.stderr
    )


def damaged_logs(data: bytes, seed: int) -> list[tuple[str, bytes]]:
    """(family, bytes) of generated damage: cuts, 1-4 bit flips, a zeroed 4 KiB span, each
    chunk's length field with a bit flipped."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(20):
        out.append(("cut", data[: int(rng.integers(8, len(data)))]))
    for _ in range(20):
        damaged = bytearray(data)
        for _ in range(int(rng.integers(1, 5))):
            position = int(rng.integers(0, len(data)))
            damaged[position] ^= 1 << int(rng.integers(8))
        out.append(("flip", bytes(damaged)))
    for _ in range(6):
        start = int(rng.integers(0, len(data) - 4096))
        out.append(("zeroed", data[:start] + bytes(4096) + data[start + 4096 :]))
    for opcode, start, _ in record_spans(data):
        if opcode == 0x06:  # a chunk: its 8-byte length after the opcode
            damaged = bytearray(data)
            damaged[start + 1 + int(rng.integers(0, 3))] ^= 1 << int(rng.integers(8))
            out.append(("chunk length", bytes(damaged)))
    return out


def readable_episodes(path: Path) -> int:
    _, columns, _ = read_log(path)
    return len(columns.episode_id)


def inspect_code(path: Path, tmp_path: Path) -> int:
    return run_cli(["inspect", "--check", path], tmp_path).returncode


def same_episodes(a, b) -> bool:
    return all(np.array_equal(getattr(a, c), getattr(b, c)) for c in COLUMNS)


def lost_text(lost: int, uncounted: int) -> str:
    text = f"{lost} episodes"
    return text + (f" + {uncounted} sources with uncountable loss" if uncounted else "")


def damaged_cases(source: Path, seed: int, tmp_path: Path):
    """The source as written, then each damaged copy of it (damaged_logs at `seed`), each in a
    folder of its own: (its number, the folder, the copy, the code inspect --check gives it)."""
    cases = [("none", source.read_bytes())] + damaged_logs(source.read_bytes(), seed=seed)
    for number, (_, data) in enumerate(cases):
        folder = tmp_path / f"case{number}"
        folder.mkdir()
        damaged = folder / "source.mcap"
        damaged.write_bytes(data)
        yield number, folder, damaged, inspect_code(damaged, folder)


# -- annotate ---------------------------------------------------------------------------------
@pytest.mark.slow  # ~10-25 s: many generated inputs through the command
def test_annotate_of_damaged_sources_carries_their_loss(source, tmp_path) -> None:
    counts = {"tried": 0, "refused": 0, "kept": 0}
    lost = uncounted = 0
    codes = set()
    # The source as written first: an intact one exits 0 whatever damage the seed draws.
    for number, folder, damaged, expected in damaged_cases(source, 34, tmp_path):
        out = folder / "out"
        result = run_cli(["annotate", damaged, "--agent", "door_agents:q", "--out", out], folder)
        counts["tried"] += 1
        if expected == 1 or not readable_episodes(damaged):  # refused, nothing written
            assert one_line_error(result), result.stderr
            assert not (out / "source.mcap").exists()
            counts["refused"] += 1
            continue
        assert result.returncode == expected, (number, result.stderr)
        assert "internal error" not in result.stderr
        _, _, report = read_log(damaged)
        written = load_corpus([out / "source.mcap"])
        assert same_episodes(written, load_corpus([damaged]))
        assert np.array_equal(written.q_values[:, 0], written.states[:, 0])  # the new agent's
        provenance = written.metadata[0].extra["annotation"]
        assert provenance["source_lost_episodes"] == len(report.lost)
        assert provenance["source_loss_uncounted"] == report.loss_uncounted
        assert provenance["source_intact"] == (expected == 0)
        if expected:
            assert "warning: " in result.stderr and "source" in result.stderr
        codes.add(expected)
        lost += len(report.lost)
        uncounted += int(report.loss_uncounted)
        counts["kept"] += 1
    assert {0, 3} <= codes and counts["refused"] and counts["kept"]
    document_count(
        "annotate",
        "a source log as written, and damaged: cut, 1-4 bits flipped, a zeroed 4 KiB span, "
        "a chunk length flipped (generated)",
        {**counts, "lost": lost_text(lost, uncounted)},
        "sources with no readable episode refused (one line); every other exits as "
        "`inspect --check` does for its "
        f"source (seen: {', '.join(map(str, sorted(codes)))}), warns how many episodes were "
        "left out, and its provenance records the source's lost and uncountable episodes; the "
        "episodes written equal the source's readable ones",
    )


def test_a_cached_report_keeps_the_loss_no_summary_counts(source, tmp_path) -> None:
    """annotate and export read through the cache: its report must say what a fresh read
    says, the gaps that make a loss uncountable included (a cache without them laundered an
    uncountable loss into a counted one)."""
    from smarla_logs.corpus import read_columns

    uncounted = 0
    for number, (_, data) in enumerate(damaged_logs(source.read_bytes(), seed=34)):
        damaged = tmp_path / f"damaged{number}.mcap"
        damaged.write_bytes(data)
        try:
            fresh = read_columns(damaged, use_cache=False)[2]
        except Exception:  # unreadable: nothing cached either
            continue
        read_columns(damaged)  # stores
        cached = read_columns(damaged)[2]  # answers from the cache
        assert cached.to_dict() == fresh.to_dict(), number
        uncounted += fresh.loss_uncounted
    assert uncounted  # the case the cache used to get wrong was among them


BAD_ANSWERS = ("raises", "text", "ragged", "too_many", "nan", "inf", "nothing", "objects")


def test_annotate_with_agents_that_answer_badly(source, tmp_path) -> None:
    refused = 0
    for name in (*BAD_ANSWERS, "complex_numbers"):
        out = tmp_path / name
        result = run_cli(
            ["annotate", source, "--agent", f"door_agents:{name}", "--out", out], tmp_path
        )
        assert one_line_error(result), (name, result.stderr)
        assert "episode 100 step 0" in result.stderr, (name, result.stderr)
        assert not (out / "source.mcap").exists()
        refused += 1
    document_count(
        "annotate",
        "an agent function that raises, or answers a string, ragged lists, 3 values for 2 "
        "actions, NaN, infinity, None, objects, complex numbers",
        {"tried": refused, "refused": refused, "kept": 0, "lost": "-"},
        'each one line naming the episode and step ("episode 100 step 0: the agent '
        "'door_agents:raises' failed (RuntimeError: ...)\"); no log written",
    )


def nan_logs(folder: Path) -> dict[str, Path]:
    """Logs whose one value is not finite: a state, a reward, a final state, a Q-value."""
    from synthetic import metadata

    from smarla_logs.logformat import LogWriter

    made = {}
    for what in ("state", "reward", "final state", "Q-value"):
        path = folder / f"{what.replace(' ', '_')}.mcap"
        with LogWriter(path, metadata(2, 4)) as writer:
            for episode in (1, 2):
                writer.begin_episode(episode, seed=episode)
                for t in range(3):
                    state = np.full(4, 0.5)
                    q = np.array([1.0, 2.0])
                    reward = 1.0
                    if episode == 2 and t == 1:
                        state = np.array([np.nan, 0, 0, 0]) if what == "state" else state
                        reward = np.inf if what == "reward" else reward
                        q = np.array([np.nan, 1.0]) if what == "Q-value" else q
                    writer.write_step(t, state, 0, q, reward=reward)
                final = np.full(4, np.inf) if what == "final state" and episode == 2 else np.ones(4)
                writer.end_episode(False, "time_limit", 3.0, final)
        made[what] = path
    return made


def test_annotate_refuses_non_finite_logged_values(tmp_path) -> None:
    logs = nan_logs(tmp_path)
    tried = 0
    for what in ("state", "reward", "final state"):
        out = tmp_path / f"out-{what}"
        result = run_cli(
            ["annotate", logs[what], "--agent", "door_agents:q", "--out", out], tmp_path
        )
        assert one_line_error(result) and "not finite" in result.stderr, result.stderr
        assert "episode 2" in result.stderr and not out.exists() or not list(out.glob("*.mcap"))
        tried += 1
    document_count(
        "annotate",
        "a log holding a NaN state, an infinite reward, an infinite final state",
        {"tried": tried, "refused": tried, "kept": 0, "lost": "-"},
        'each one line naming the episode and step ("episode 2 step 1: the logged state is '
        'not finite"); nothing written',
    )


def test_annotate_and_import_are_whole_and_alone(source, minari_home, tmp_path) -> None:
    """A folder holding a file they did not write (another log) is refused, with --overwrite
    too; their own earlier output is refused without --overwrite and replaced whole with it;
    no lock or staging folder stays in or beside the folder (issue 48, item 4)."""
    dataset_id = exported(source, "doors/clobber-v0", tmp_path)
    verbs = {
        "annotate": ["annotate", source, "--agent", "door_agents:q", "--out"],
        "import minari": ["import", "minari", dataset_id, "--out"],
    }
    tried = 0
    for verb, args in verbs.items():
        mixed = tmp_path / f"mixed-{verb[:6]}"
        mixed.mkdir()
        theirs = {"source.mcap": b"someone else's log", "synthetic-000.mcap": b"another"}
        for name, data in theirs.items():
            (mixed / name).write_bytes(data)
        for extra in ([], ["--overwrite"]):
            result = run_cli([*args, mixed, *extra], tmp_path)
            tried += 1
            assert one_line_error(result), result.stderr
            assert f"{mixed}: holds files smarla did not write (" in result.stderr, result.stderr
            assert held(mixed) == theirs and not beside(mixed)
        own = tmp_path / f"own-{verb[:6]}"
        assert run_cli([*args, own], tmp_path).returncode == 0
        assert only_this_run(own) and not beside(own)  # no .smarla.lock left in it
        before = held(own)
        result = run_cli([*args, own], tmp_path)
        assert one_line_error(result) and f"earlier `smarla {verb}`" in result.stderr
        assert held(own) == before
        assert run_cli([*args, own, "--overwrite"], tmp_path).returncode == 0
        assert only_this_run(own) and not beside(own)
        tried += 2
    document_count(
        "annotate, import minari",
        "an output folder holding another log (with and without --overwrite); the command's "
        "own earlier output",
        {"tried": tried, "refused": tried - 2, "kept": 2, "lost": "-"},
        'refused in one line ("OUT: holds files smarla did not write (source.mcap, '
        'synthetic-000.mcap); ...", with --overwrite too), every file byte-identical; an '
        "earlier output of their own refused without --overwrite and replaced whole with it; "
        "written beside the folder and moved in whole, no lock left in it (they mixed their "
        "logs with the folder's, replaced a user's log with --overwrite and left an empty "
        ".smarla.lock in it before issue 48)",
    )


# -- agent zips -------------------------------------------------------------------------------
class _Marker:
    """Pickled, creates a file when unpickled: what a hostile zip would run."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def rezipped(source: Path, target: Path, replace: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(source) as original, zipfile.ZipFile(target, "w") as new:
        for item in original.infolist():
            new.writestr(item.filename, replace.get(item.filename, original.read(item)))
    return target


def zip_data(path: Path) -> dict:
    with zipfile.ZipFile(path) as archive:
        return json.loads(archive.read("data"))


def probe_q(agent) -> np.ndarray:
    rng = np.random.default_rng(0)
    return agent.q_values_batch(rng.normal(size=(64, 4)).astype(np.float32))


@pytest.mark.slow  # torch and stable-baselines3
def test_shipped_agents_read_as_data_give_sb3s_own_q_values() -> None:
    import torch
    from stable_baselines3 import DQN

    from recorders.agents import TorchQAgent, load_agent

    for case in ("cartpole", "mountaincar", "highway"):
        path = AGENTS / f"{case}.zip"
        agent = load_agent(path)
        assert type(agent) is TorchQAgent
        model = DQN.load(str(path), device="cpu")  # SB3's own loading: these zips are ours
        assert agent.observation_shape == model.observation_space.shape
        observations = np.random.default_rng(1).normal(size=(2000, *agent.observation_shape))
        observations = (observations * 3).astype(np.float32)
        with torch.inference_mode():
            expected = model.q_net(torch.as_tensor(observations)).numpy().astype(np.float64)
        assert np.array_equal(agent.q_values_batch(observations), expected), case


@pytest.mark.slow  # torch
def test_agent_zips_with_a_pickled_payload_run_nothing(tmp_path) -> None:
    import torch

    from recorders.agents import load_agent
    from smarla_logs.base.errors import RecordingError

    base = AGENTS / "cartpole.zip"
    marker = tmp_path / "marker"
    payload = base64.b64encode(pickle.dumps(_Marker(marker))).decode()
    data = zip_data(base)
    in_space = json.loads(json.dumps(data))
    in_space["observation_space"][":serialized:"] = payload  # beside readable fields
    only_pickle = json.loads(json.dumps(data))
    only_pickle["policy_kwargs"] = {":type:": "<class 'dict'>", ":serialized:": payload}
    weights = io.BytesIO()
    torch.save({"q_net.q_net.0.weight": _Marker(marker)}, weights)
    zips = {
        "data: observation_space's pickle": rezipped(
            base, tmp_path / "a.zip", {"data": json.dumps(in_space).encode()}
        ),
        "data: policy_kwargs only as a pickle": rezipped(
            base, tmp_path / "b.zip", {"data": json.dumps(only_pickle).encode()}
        ),
        "policy.pth: a pickled object": rezipped(
            base, tmp_path / "c.zip", {"policy.pth": weights.getvalue()}
        ),
    }
    outcomes = {}
    for name, path in zips.items():
        try:
            agent = load_agent(path)
            outcomes[name] = np.array_equal(probe_q(agent), probe_q(load_agent(base)))
        except RecordingError as exc:
            assert "\n" not in str(exc)
            outcomes[name] = "refused"
        assert not marker.exists(), name  # the payload never ran
    assert outcomes == {
        "data: observation_space's pickle": True,  # never decoded: the JSON fields suffice
        "data: policy_kwargs only as a pickle": "refused",
        "policy.pth: a pickled object": "refused",
    }
    result = run_cli(
        ["annotate", tmp_path / "x.mcap", "--agent", zips["policy.pth: a pickled object"],
         "--out", tmp_path / "o"], tmp_path,
    )  # fmt: skip
    assert one_line_error(result) and not marker.exists()
    document_count(
        "agent zip",
        "a pickled payload that creates a file: in data's observation_space, as policy_kwargs' "
        "only form, as policy.pth",
        {"tried": 3, "refused": 2, "kept": 1, "lost": "-"},
        'the payload never runs (no file created): `data` is read as JSON, its ":serialized:" '
        "blobs never decoded, policy.pth by `torch.load(weights_only=True)`; the zip whose "
        "readable fields suffice loads with the same Q-values; the others are refused with one "
        'line (policy_kwargs: "pass --trust-agent ...")',
    )


@pytest.mark.slow  # torch and stable-baselines3
def test_a_zip_readable_only_by_unpickling_needs_trust_agent(tmp_path, source) -> None:
    """policy_kwargs as SB3 writes them when they hold a class (here stripped of their
    readable keys): refused with one line, loaded by SB3 only with --trust-agent."""
    import cloudpickle  # SB3's own serializer: this zip is made, not read, by the test

    from recorders.agents import load_agent
    from smarla_logs.base.errors import RecordingError

    base = AGENTS / "cartpole.zip"
    data = zip_data(base)
    blob = base64.b64encode(cloudpickle.dumps({"net_arch": [256, 256]})).decode()
    data["policy_kwargs"] = {":type:": "<class 'dict'>", ":serialized:": blob}
    pickled = rezipped(base, tmp_path / "pickled.zip", {"data": json.dumps(data).encode()})
    with pytest.raises(RecordingError, match="pass --trust-agent"):
        load_agent(pickled)
    assert np.array_equal(probe_q(load_agent(pickled, trust=True)), probe_q(load_agent(base)))
    cartpole_log = TESTS / "data" / "formats" / "1.2" / "cartpole.mcap"
    args = ["annotate", cartpole_log, "--agent", pickled, "--out", tmp_path / "out"]
    result = run_cli(args, tmp_path)
    assert one_line_error(result) and "--trust-agent" in result.stderr
    assert run_cli([*args, "--trust-agent"], tmp_path).returncode == 0
    record = ["record", "cartpole", "--episodes", "1", "--agent", pickled, "--out", tmp_path / "r"]
    result = run_cli(record, tmp_path)
    assert one_line_error(result) and "--trust-agent" in result.stderr
    assert run_cli([*record, "--trust-agent", "--no-scene"], tmp_path).returncode == 0
    assert (
        load_corpus([tmp_path / "r"]).metadata[0].agent_sha256
        == hashlib.sha256(pickled.read_bytes()).hexdigest()
    )


def forged_zips(base: Path, folder: Path) -> dict[str, Path]:
    import torch

    data = zip_data(base)
    with zipfile.ZipFile(base) as archive:
        weights = torch.load(io.BytesIO(archive.read("policy.pth")), weights_only=True)

    def with_data(name: str, edit) -> None:
        forged = json.loads(json.dumps(data))
        edit(forged)
        made[name] = rezipped(
            base, folder / f"{len(made)}.zip", {"data": json.dumps(forged).encode()}
        )

    def with_weights(name: str, edit) -> None:
        forged = dict(weights)
        edit(forged)
        body = io.BytesIO()
        torch.save(forged, body)
        made[name] = rezipped(base, folder / f"{len(made)}.zip", {"policy.pth": body.getvalue()})

    def policy_kwargs(**kwargs):  # as SB3 writes a dict it had to pickle
        return lambda d: d.update(policy_kwargs={":serialized:": "", **kwargs})

    def space_type(space: str, kind: str):
        return lambda d: d[space].update({":type:": f"<class 'gymnasium.spaces.{kind}'>"})

    def nan_weights(w) -> None:
        w["q_net.q_net.0.weight"] = torch.full_like(w["q_net.q_net.0.weight"], float("nan"))

    made: dict[str, Path] = {}
    with_data("no observation space", lambda d: d.pop("observation_space"))
    with_data("shape as a string", lambda d: d["observation_space"].update(_shape="(4,)"))
    with_data("a Dict observation space", space_type("observation_space", "dict.Dict"))
    with_data("action count not a number", lambda d: d["action_space"].update(n="two"))
    with_data("a Box action space", space_type("action_space", "box.Box"))
    with_data("net_arch unlike the weights", lambda d: d.update(policy_kwargs={"net_arch": [64]}))
    with_data("activation os.system", policy_kwargs(activation_fn="<class 'os.system'>"))
    with_data(
        "another features extractor",
        policy_kwargs(features_extractor_class="<class 'evil.Extractor'>"),
    )
    with_data("an unknown policy setting", lambda d: d.update(policy_kwargs={"dueling": True}))
    made["data not JSON"] = rezipped(base, folder / "nojson.zip", {"data": b"{not json"})
    made["data nested 100000 deep"] = rezipped(
        base, folder / "deep.zip", {"data": b"[" * 100000 + b"]" * 100000}
    )
    with_weights("a NaN weight", nan_weights)
    with_weights(
        "a layer of another shape", lambda w: w.update({"q_net.q_net.4.bias": torch.zeros(3)})
    )
    with_weights("a layer missing", lambda w: w.pop("q_net.q_net.2.bias"))
    with_weights(
        "a CNN's extra layer",
        lambda w: w.update({"q_net.features_extractor.cnn.0.weight": torch.zeros(1)}),
    )
    return made


@pytest.mark.slow  # torch
def test_forged_and_damaged_agent_zips(tmp_path) -> None:
    from recorders.agents import load_agent
    from smarla_logs.base.errors import RecordingError

    base = AGENTS / "cartpole.zip"
    reference = probe_q(load_agent(base))
    forged = forged_zips(base, tmp_path)
    for name, path in forged.items():
        with pytest.raises(RecordingError) as refused:
            load_agent(path)
        assert "\n" not in str(refused.value), name
    document_count(
        "agent zip",
        "forged (valid zip, edited JSON or weights): " + ", ".join(forged),
        {"tried": len(forged), "refused": len(forged), "kept": 0, "lost": "-"},
        "each refused with one line naming the zip and the field",
    )
    data = base.read_bytes()
    rng = np.random.default_rng(34)
    counts = {"tried": 0, "refused": 0, "kept": 0}
    for number in range(40):
        damaged = bytearray(data[: int(rng.integers(1, len(data)))] if number < 10 else data)
        if number >= 10:
            for _ in range(int(rng.integers(1, 5))):
                damaged[int(rng.integers(0, len(data)))] ^= 1 << int(rng.integers(8))
        path = tmp_path / f"damaged{number}.zip"
        path.write_bytes(bytes(damaged))
        counts["tried"] += 1
        try:
            agent = load_agent(path)
        except RecordingError as exc:
            assert "\n" not in str(exc)
            counts["refused"] += 1
            continue
        assert np.array_equal(probe_q(agent), reference)  # the bytes it reads are intact
        counts["kept"] += 1
    document_count(
        "agent zip",
        "cartpole.zip cut at a random byte (10) or with 1-4 bits flipped (30), generated",
        {**counts, "lost": 0},
        "refused with one line (not a zip, a CRC mismatch in data or policy.pth, a damaged "
        "member), or loaded with Q-values identical to the intact zip's (the zip's CRCs "
        "guard the two members it reads; the rest, the optimizer's state among them, is "
        "never read)",
    )


# -- Minari -----------------------------------------------------------------------------------
@pytest.fixture
def minari_home(tmp_path, monkeypatch):
    import minari  # noqa: F401 - the minari extra

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    return tmp_path / "minari"


def exported(log: Path, dataset_id: str, tmp_path: Path) -> str:
    result = run_cli(["export", "minari", log, "--dataset-id", dataset_id], tmp_path)
    assert result.returncode == 0, result.stderr
    return dataset_id


def dataset_folder(dataset_id: str) -> Path:
    from minari.storage import get_dataset_path

    return Path(get_dataset_path(dataset_id))


def copied(dataset_id: str, new_id: str) -> Path:
    """A copy of a local dataset under another id; returns its data folder."""
    target = dataset_folder(new_id)
    shutil.copytree(dataset_folder(dataset_id), target)
    metadata = target / "data" / "metadata.json"
    meta = json.loads(metadata.read_text())
    meta["dataset_id"] = new_id
    metadata.write_text(json.dumps(meta))
    return target / "data"


def edit_recording(data: Path, edit) -> None:
    metadata = data / "metadata.json"
    meta = json.loads(metadata.read_text())
    meta["smarla_recording"] = edit(meta["smarla_recording"])
    metadata.write_text(json.dumps(meta))


def edit_hdf5(data: Path, edit) -> None:
    import h5py

    with h5py.File(data / "main_data.hdf5", "r+") as file:
        edit(file)


def replaced(group, name: str, values) -> None:
    del group[name]
    group[name] = values


def forged_datasets(base_id: str) -> dict[str, tuple[str, list[str]]]:
    """name -> (dataset id, extra import arguments), each forged from a copy of base_id."""
    made = {}

    def forge(name: str, edit, *, recording=None, args=()):
        new_id = f"forged/case{len(made)}-v0"
        data = copied(base_id, new_id)
        if recording is not None:
            edit_recording(data, recording)
        if edit is not None:
            edit(data)
        made[name] = (new_id, list(args))

    def json_edit(change):
        return lambda text: json.dumps(change(json.loads(text)))

    def without(key):
        return json_edit(lambda r: {k: v for k, v in r.items() if k != key})

    def metadata_edit(change):
        def edit(data):
            path = data / "metadata.json"
            path.write_text(json.dumps(change(json.loads(path.read_text()))))

        return edit

    def set_value(episode: int, array: str, where, value):
        def edit(data: Path) -> None:
            edit_hdf5(data, lambda f: f[f"episode_{episode}"][array].__setitem__(where, value))

        return edit

    def zero_steps(data: Path) -> None:
        def edit(file) -> None:
            group = file["episode_0"]
            for key in ("actions", "rewards", "terminations", "truncations"):
                replaced(group, key, group[key][:0])
            replaced(group, "observations", group["observations"][:1])

        edit_hdf5(data, edit)

    def one_observation_short(data: Path) -> None:
        edit_hdf5(
            data,
            lambda f: replaced(f["episode_4"], "observations", f["episode_4"]["observations"][:-1]),
        )

    def nan_q_value(data: Path) -> None:
        edit_hdf5(
            data, lambda f: f["episode_5"]["infos"]["smarla_q_values"].__setitem__((0, 0), np.nan)
        )

    def nan_return(text: str) -> str:
        recording = json.loads(text)
        return json.dumps(recording).replace('"episode_return": [', '"episode_return": [NaN, ', 1)

    def strings_for_ids(r: dict) -> dict:
        return {**r, "episode_id": [str(i) for i in r["episode_id"]]}

    forge("smarla_recording cut short", None, recording=lambda text: text[: len(text) // 2])
    forge("smarla_recording not JSON", None, recording=lambda text: "{case: cartpole")
    forge("smarla_recording without its episode ids", None, recording=without("episode_id"))
    forge("smarla_recording without its case", None, recording=without("case"))
    forge("episode ids as strings", None, recording=json_edit(strings_for_ids))
    forge(
        "fewer episode ids than episodes",
        None,
        recording=json_edit(lambda r: {**r, "episode_id": r["episode_id"][:-1]}),
    )
    forge(
        "a case naming a path",
        None,
        recording=json_edit(lambda r: {**r, "case": "../../escaped"}),
    )
    forge("an extra, NaN episode return", None, recording=nan_return)
    forge(
        "total_episodes larger than the episodes present",
        metadata_edit(lambda m: {**m, "total_episodes": m["total_episodes"] + 3}),
    )
    forge("metadata.json not JSON", lambda d: (d / "metadata.json").write_text("{"))
    forge("a zero-step episode", zero_steps)
    forge("a NaN observation", set_value(1, "observations", (2, 0), np.nan))
    forge("an infinite reward", set_value(2, "rewards", 1, np.inf))
    forge("an action out of range", set_value(3, "actions", 0, 7))
    forge("one observation too few", one_observation_short)
    forge("NaN Q-values in the infos", nan_q_value)
    forge("an episode group missing", lambda d: edit_hdf5(d, lambda f: f.__delitem__("episode_6")))
    forge(
        "--unsafe-when info:KEY naming a key no step has",
        None,
        args=["--unsafe-when", "info:nokey", "--agent", "door_agents:q"],
    )
    return made


def imported_or_refused(dataset_id: str, args: list[str], tmp_path: Path, out: Path):
    result = run_cli(["import", "minari", dataset_id, *args, "--out", out], tmp_path)
    assert "internal error" not in result.stderr and "Traceback" not in result.stderr
    return result


@pytest.mark.slow  # ~10-25 s: many generated inputs through the command
def test_minari_import_of_forged_datasets(source, minari_home, tmp_path) -> None:
    base_id = exported(source, "doors/base-v0", tmp_path)
    forged = forged_datasets(base_id)
    for number, (name, (dataset_id, args)) in enumerate(forged.items()):
        out = tmp_path / f"out{number}"
        result = imported_or_refused(dataset_id, args, tmp_path, out)
        assert one_line_error(result), (name, result.stderr)
        assert not list(out.glob("*.mcap")), name
    assert not (tmp_path.parent / "escaped-000.mcap").exists()
    bad_ids = ("abc", "ns/name", "ns/name-v-1", "ns/name-vX")
    for bad in bad_ids:
        for args in (["import", "minari", bad, "--out", tmp_path / "x"],
                     ["export", "minari", source, "--dataset-id", bad]):  # fmt: skip
            result = run_cli(args, tmp_path)
            assert one_line_error(result) and "not a Minari dataset id" in result.stderr, bad
    tried = len(forged) + 2 * len(bad_ids)
    document_count(
        "import minari",
        "forged datasets: ids `abc`, `ns/name`, `ns/name-v-1`, `ns/name-vX` (import and "
        "export), " + ", ".join(forged),
        {"tried": tried, "refused": tried, "kept": 0, "lost": "-"},
        "each one line naming the dataset (and the episode where there is one); no log "
        "written; the case naming a path writes nothing outside --out",
    )


def foreign_dataset(dataset_id: str, *, episodes: int, infos: bool) -> str:
    """A dataset as another tool writes it: no smarla metadata; infos=None where asked."""
    import warnings

    import gymnasium as gym
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    buffers = []
    for i in range(episodes):
        rng = np.random.default_rng(i)
        n = 3 + i
        ends = np.zeros(n, dtype=bool)
        ends[-1] = True
        buffers.append(EpisodeBuffer(
            id=i, seed=i, observations=rng.normal(size=(n + 1, 4)),
            actions=np.zeros(n, dtype=np.int64), rewards=list(np.ones(n)),
            terminations=list(ends), truncations=list(np.zeros(n, dtype=bool)),
            infos={"fell": ends.astype(float)} if infos else None,
        ))  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        minari.create_dataset_from_buffers(
            dataset_id,
            buffers,
            observation_space=gym.spaces.Box(-np.inf, np.inf, (4,), np.float64),
            action_space=gym.spaces.Discrete(2),
            algorithm_name="another tool",
        )
    return dataset_id


def test_minari_import_of_foreign_datasets(minari_home, tmp_path) -> None:
    no_infos = foreign_dataset("other/no-infos-v0", episodes=4, infos=False)
    args = ["--unsafe-when", "terminated", "--agent", "door_agents:q"]
    result = imported_or_refused(no_infos, args, tmp_path, tmp_path / "a")
    assert result.returncode == 0, result.stderr
    corpus = load_corpus([tmp_path / "a"])
    assert corpus.n_episodes == 4 and corpus.unsafe.all()
    empty = foreign_dataset("other/empty-v0", episodes=0, infos=True)
    result = imported_or_refused(empty, args, tmp_path, tmp_path / "b")
    assert one_line_error(result) and "no episodes" in result.stderr
    assert not list((tmp_path / "b").glob("*.mcap"))
    with_key = foreign_dataset("other/with-key-v0", episodes=3, infos=True)
    keyed = ["--unsafe-when", "info:fell", "--agent", "door_agents:q"]
    result = imported_or_refused(with_key, keyed, tmp_path, tmp_path / "c")
    assert result.returncode == 0 and load_corpus([tmp_path / "c"]).unsafe.all()
    document_count(
        "import minari",
        "another tool's datasets: infos=None (Minari allows it), 0 episodes, an info key",
        {"tried": 3, "refused": 1, "kept": 2, "lost": 0},
        'infos=None imports (the rule `terminated` needs none); 0 episodes is one line ("the '
        'dataset holds no episodes: nothing to import"), not "wrote 0 log(s)"; info:KEY labels '
        "the steps whose info holds it",
    )


@pytest.mark.slow  # ~10-25 s: many generated inputs through the command
def test_minari_import_of_damaged_hdf5(source, minari_home, tmp_path) -> None:
    base_id = exported(source, "doors/hdf5-v0", tmp_path)
    original = load_corpus([source])
    data = (dataset_folder(base_id) / "data" / "main_data.hdf5").read_bytes()
    rng = np.random.default_rng(34)
    counts = {"tried": 0, "refused": 0, "kept": 0}
    altered = 0
    for number in range(40):
        new_id = f"damaged/case{number}-v0"
        folder = copied(base_id, new_id)
        damaged = bytearray(data)
        if number < 20:  # a zeroed 4 KiB span
            start = int(rng.integers(0, len(data) - 4096))
            damaged[start : start + 4096] = bytes(4096)
        else:
            for _ in range(int(rng.integers(1, 5))):
                damaged[int(rng.integers(0, len(data)))] ^= 1 << int(rng.integers(8))
        (folder / "main_data.hdf5").write_bytes(bytes(damaged))
        out = tmp_path / f"out{number}"
        result = imported_or_refused(new_id, [], tmp_path, out)
        counts["tried"] += 1
        if result.returncode != 0:
            assert one_line_error(result), result.stderr
            assert not list(out.glob("*.mcap"))
            counts["refused"] += 1
            continue
        back = load_corpus([out])
        counts["kept"] += 1
        if not (back.n_episodes == original.n_episodes and same_episodes(back, original)):
            altered += 1  # HDF5 keeps no checksum: bytes of values can change unseen
    assert counts["refused"] and counts["kept"]
    document_count(
        "import minari",
        "an exported dataset's main_data.hdf5 with a zeroed 4 KiB span (20) or 1-4 bits "
        "flipped (20), generated",
        {**counts, "lost": f"{altered} imports with altered values"},
        "refused with one line where h5py or the checks see it (unreadable groups, non-finite "
        "or out-of-range values, shapes that disagree); the rest import finite, well-shaped "
        "episodes, but HDF5 stores no checksum, so bytes of values changed inside a dataset "
        "cannot be told from real ones: the altered imports are counted here",
    )


@pytest.mark.slow  # ~10-25 s: many generated inputs through the command
def test_minari_export_of_damaged_logs_carries_their_loss(source, minari_home, tmp_path) -> None:
    import minari

    counts = {"tried": 0, "refused": 0, "kept": 0}
    lost = uncounted = 0
    codes = set()
    carried_back = False
    for number, (_, data) in enumerate(damaged_logs(source.read_bytes(), seed=35)[::2]):
        folder = tmp_path / f"case{number}"
        folder.mkdir()
        damaged = folder / "source.mcap"
        damaged.write_bytes(data)
        expected = inspect_code(damaged, folder)
        dataset_id = f"export/case{number}-v0"
        result = run_cli(["export", "minari", damaged, "--dataset-id", dataset_id], folder)
        counts["tried"] += 1
        if expected == 1 or not readable_episodes(damaged):
            assert one_line_error(result), result.stderr
            assert not dataset_folder(dataset_id).exists()
            counts["refused"] += 1
            continue
        assert result.returncode == expected, (number, result.stderr)
        _, _, report = read_log(damaged)
        dataset = minari.load_dataset(dataset_id)
        assert dataset.total_episodes == load_corpus([damaged]).n_episodes
        recording = json.loads(dataset.storage.metadata["smarla_recording"])
        assert recording["source_damage"]["source_lost_episodes"] == len(report.lost)
        assert recording["source_damage"]["source_loss_uncounted"] == report.loss_uncounted
        if report.lost and not carried_back:  # and back: the loss travels with an import
            imported = run_cli(["import", "minari", dataset_id, "--out", folder / "back"], folder)
            assert imported.returncode == 0, imported.stderr
            back = load_corpus([folder / "back"]).metadata[0].extra["import"]
            assert back["source_damage"]["source_lost_episodes"] == len(report.lost)
            carried_back = True
        codes.add(expected)
        lost += len(report.lost)
        uncounted += int(report.loss_uncounted)
        counts["kept"] += 1
    assert counts["refused"] and counts["kept"] and 3 in codes and carried_back
    logs = nan_logs(tmp_path)
    for what, path in logs.items():
        dataset_id = f"export/nan-{what.replace(' ', '-').lower()}-v0"
        result = run_cli(["export", "minari", path, "--dataset-id", dataset_id], tmp_path)
        assert one_line_error(result) and "not finite" in result.stderr, result.stderr
        assert not dataset_folder(dataset_id).exists()
    empty = write_log(tmp_path / "empty.mcap", [], state_dim=4, open_episode=(1, 2))
    result = run_cli(["export", "minari", empty, "--dataset-id", "export/empty-v0"], tmp_path)
    assert one_line_error(result) and "no complete episode" in result.stderr
    document_count(
        "export minari",
        "a damaged log (generated, as for annotate)",
        {**counts, "lost": lost_text(lost, uncounted)},
        "logs with no readable episode refused, no dataset left; every other exits as "
        f"`inspect --check` does for it (seen: {', '.join(map(str, sorted(codes)))}), "
        'warns, and the dataset\'s `smarla_recording` metadata holds the loss ("source_damage"), '
        "which an import of it carries on into the logs' provenance",
    )
    refused = len(logs) + 1
    document_count(
        "export minari",
        "a log holding a NaN state, an infinite reward or final state, a NaN Q-value; a log "
        "of no complete episode",
        {"tried": refused, "refused": refused, "kept": 0, "lost": "-"},
        "each one line naming the file, episode and step; no dataset created",
    )


def test_the_generated_inputs_are_the_same_on_every_run(source, tmp_path) -> None:
    """The table's counts are reproducible: the source log is written byte for byte the same,
    and the damage drawn from it too."""
    again = write_log(tmp_path / "again.mcap", EPISODES, state_dim=4)
    assert again.read_bytes() == source.read_bytes()
    first = [hashlib.sha256(d).hexdigest() for _, d in damaged_logs(source.read_bytes(), 34)]
    second = [hashlib.sha256(d).hexdigest() for _, d in damaged_logs(again.read_bytes(), 34)]
    assert first == second and len(set(first)) > 40


# -- names: a name from a user or a file is data, never a path, a link or markup --------------
HOSTILE_NAMES = {
    "../ up and out": "../../victim/precious",
    "an absolute path": "/tmp/victim/precious",
    "a javascript: URL": "javascript:alert(document.domain)",
    "raw HTML": '<img src=x onerror="alert(1)">',
    "a newline": "case\n# injected heading",
    "Markdown link syntax": "[click](javascript:alert(1))",
    "a table cell's end": "a | b",
    "only dots": "..",
    "500 characters": "x" * 500,
}


def test_hostile_names_through_the_name_helpers() -> None:
    """Each of smarla_logs/base/names.py's uses with every hostile name: a file name is refused
    naming its option; a link is one relative path whose segments cannot carry a scheme, a
    '/' or '..'; text in Markdown and HTML carries no live markup, on one line."""
    import html

    from smarla_logs.base.errors import OutputError
    from smarla_logs.base.names import (
        checked_link,
        file_name,
        html_text,
        markdown_text,
        relative_link,
    )

    refused = 0
    for label, name in HOSTILE_NAMES.items():
        with pytest.raises(OutputError, match="^--name: ") as caught:
            file_name(name, "--name")
        assert "\n" not in str(caught.value) and len(str(caught.value)) < 200, label
        refused += 1
        if set(name) != {"."}:
            link = relative_link(name, "report", "index.html")
            assert link.startswith("./") and link.endswith("/report/index.html"), label
            segment = link[2 : -len("/report/index.html")]
            assert "/" not in segment and ":" not in segment and "<" not in segment, label
            assert checked_link(link) == link
            attribute = html_text(link)
            assert '"' not in attribute and "<" not in attribute
        shown_md, shown_html = markdown_text(name), html_text(name)
        assert "\n" not in shown_md and "<" not in shown_md, label
        assert "](" not in shown_md.replace("\\]", ""), label  # only an escaped bracket
        assert "|" not in shown_md.replace("\\|", ""), label
        assert "<" not in shown_html and '"' not in shown_html, label
        assert html.unescape(shown_html) == " ".join(name.split())  # the same words shown
    for href in ("javascript:alert(1)", " JavaScript:x", "data:text/html,x", "//host/x", "/etc"):
        with pytest.raises(OutputError, match="not a relative link"):
            checked_link(href)
    for plain in ("cartpole", "highway-fast-v0", "my_case.v2"):
        assert file_name(plain, "--name") == plain
    document_count(
        "names",
        "a name with ../, an absolute path, javascript:, raw HTML, a newline, Markdown link "
        "syntax, a table cell's end, only dots, 500 characters (smarla_logs/base/names.py)",
        {"tried": refused, "refused": refused, "kept": 0, "lost": "-"},
        "as a file name each refused, naming its option (\"--name: '../../victim/precious' is "
        'not a file name (...)"); as a link each a relative path, percent-encoded segment by '
        "segment (`./javascript%3Aalert...`); as text, escaped (`&lt;img ...`, `\\|`) on one "
        "line; javascript:, data:, // and absolute hrefs refused",
    )


@pytest.mark.slow  # records with a gymnasium env
def test_record_name_never_leaves_out(tmp_path) -> None:
    victim = tmp_path / "victim"
    victim.mkdir()
    precious = victim / "precious-seed0-000.mcap"
    precious.write_text("a user's file")
    base = ["record", "--env", "CartPole-v1", "--unsafe-when", "terminated", "--episodes", "1"]
    base += ["--agent", "door_agents:q", "--out", tmp_path / "out"]
    tried = 0
    for name, extra in (
        ("../victim/precious", ["--overwrite"]),
        ("../victim/precious", []),
        (str(victim / "precious"), ["--overwrite"]),
        ("a\nb", []),
        ("x" * 500, []),
    ):
        result = run_cli([*base, "--name", name, *extra], tmp_path)
        assert one_line_error(result) and "--name: " in result.stderr, result.stderr
        assert precious.read_text() == "a user's file"
        assert sorted(victim.iterdir()) == [precious]
        tried += 1
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())
    result = run_cli([*base, "--name", "my-case"], tmp_path)
    assert result.returncode == 0 and (tmp_path / "out" / "my-case-seed0-000.mcap").is_file()
    document_count(
        "record",
        "--name ../victim/precious (with and without --overwrite), an absolute path, a "
        "newline, 500 characters",
        {"tried": tried, "refused": tried, "kept": 0, "lost": "-"},
        "each one line naming --name before anything is recorded; the user's file outside "
        "--out byte-identical (it used to be replaced with --overwrite)",
    )


@pytest.mark.slow  # fits, replays, evaluates and renders a case (~10 s)
def test_analyse_pages_show_a_hostile_case_folder_as_text(tmp_path) -> None:
    """A case folder named with a javascript: URL and raw HTML: index.html links it by a
    relative, percent-encoded path and shows its name as text; index.md carries no raw HTML
    and no link but a relative one."""
    name = "javascript:alert(document.domain)<img src=x onerror=alert(1)>"
    samples = tmp_path / "samples"
    for split, first in (("train", 0), ("test", 100)):
        folder = samples / name / split
        folder.mkdir(parents=True)
        write_log(folder / "l.mcap", [(first + i, 4 + i % 3, i % 2 == 0) for i in range(14)])
    out = tmp_path / "analysis"
    args = ["analyse", samples, "--out", out, "--model", "smarla", "--trees", "3"]
    result = run_cli([*args, "--false-alarm-rate", "0.3"], tmp_path)
    assert result.returncode == 0, result.stderr
    page = (out / "index.html").read_text()
    index = (out / "index.md").read_text()
    hrefs = re.findall(r'href="([^"]*)"', page)
    schemes = [h for h in hrefs if re.match(r"[A-Za-z][A-Za-z0-9+.-]*:", h) and h != "data:,"]
    assert hrefs and not schemes, hrefs  # relative links only (and the page's empty icon)
    assert "javascript:" not in "".join(hrefs) and "<img" not in page
    assert "&lt;img src=x onerror=alert(1)&gt;" in page  # shown, as text
    links = re.findall(r"\]\(([^)]*)\)", index)
    assert len(links) == 1 and links[0].startswith("./"), links
    assert "<img" not in index and "&lt;img src=x onerror=alert(1)>" in index
    assert urllib.parse.unquote(links[0]) == f"./{name}/report/index.md"  # it leads there
    assert (out / name / "report" / "index.md").is_file()
    document_count(
        "analyse",
        "a case folder named `javascript:alert(document.domain)<img src=x onerror=alert(1)>`",
        {"tried": 1, "refused": 0, "kept": 1, "lost": "-"},
        "analysed; index.html links it by `./javascript%3Aalert%28...%29/report/index.html` "
        "and shows the name escaped; index.md's link is relative and percent-encoded, its "
        "text `&lt;img ...` (it carried raw HTML and a javascript: link)",
    )


# -- full disks and read-only folders: every writer ends in one line ---------------------------
@pytest.fixture(scope="module")
def forest_file(tmp_path_factory, source) -> Path:
    """A small SMARLA monitor of the source log's case."""
    from smarla_logs.monitors.smarla import SafetyMonitor

    path = tmp_path_factory.mktemp("forest") / "monitor.npz"
    SafetyMonitor.fit(load_corpus([source]), d=2.0, trees=3, holdout=0).save(path)
    return path


@contextlib.contextmanager
def file_size_limit(limit: int):
    """A simulated full disk the kernel enforces on every writer (h5py, rerun, matplotlib,
    our own), without root: writing past `limit` bytes of one file fails with EFBIG."""
    before = resource.getrlimit(resource.RLIMIT_FSIZE)
    handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG, not a killed process
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, before[1]))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, before)
        signal.signal(signal.SIGXFSZ, handler)


def small_tmpfs(folder: Path, options: str):
    """A real full (or read-only) filesystem: a tmpfs mounted at `folder` (needs root)."""
    return mounted(["-t", "tmpfs", "-o", options, "tmpfs"], folder, "mounting a tmpfs")


FULL_DISKS = {  # how the disk is made: the words of its refusal
    "a simulated full disk (each file limited to 64 KiB: EFBIG)": ("limit", "File too large"),
    "a full 64 KiB tmpfs (ENOSPC)": ("size=64k", "No space left on device"),
    "a read-only tmpfs (EROFS)": ("size=1m,ro", "Read-only file system"),
}


def left_behind(folder: Path) -> list[str]:
    """Temporaries, locks and staging folders under `folder`."""
    from smarla_logs.io.atomic import LOCK_NAME

    return [
        str(p.relative_to(folder))
        for p in folder.rglob("*")
        if ".tmp" in p.name or p.name.endswith(LOCK_NAME) or p.name.startswith(".smarla-export-")
        or (".smarla-" in p.name and p.name.endswith(".partial"))
    ]  # fmt: skip


@pytest.mark.parametrize("disk", list(FULL_DISKS))
def test_writers_on_a_full_or_read_only_disk(disk, source, forest_file, tmp_path, monkeypatch):
    from minari.storage import get_dataset_path

    where = tmp_path / "disk"
    kind, reason = FULL_DISKS[disk]
    if kind == "limit":
        where.mkdir()
        full = file_size_limit(64 << 10)
    else:
        full = small_tmpfs(where, kind)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(where / "minari"))
    load_corpus([source])  # its cache written now, not under the limit
    commands = {
        "evaluate": (  # its own training log, allowed: the write is what is tested
            ["evaluate", forest_file, source, "--out", where / "e", "--allow-training-episodes"],
            where / "e",
        ),
        "viz": (["viz", forest_file, source, "--out", where / "v.rrd"], where / "v.rrd"),
        "export minari": (
            ["export", "minari", source, "--dataset-id", "doors/full-v0"],
            Path(get_dataset_path("doors/full-v0")) if kind == "limit" else where,
        ),
    }
    with full:
        for name, (args, output) in commands.items():
            result = run_cli(args, tmp_path)
            assert one_line_error(result), (name, result.stderr)
            assert str(output) in result.stderr, (name, result.stderr)
            assert "site-packages" not in result.stderr, (name, result.stderr)
            assert not left_behind(where), (name, left_behind(where))
            if not (name == "export minari" and kind == "limit"):  # there: the child's crash
                assert reason in result.stderr, (name, result.stderr)
    assert not (where / "e").exists() and not (where / "v.rrd").exists()
    if kind == "limit":  # the same id exports once there is room: nothing blocks it
        assert not Path(get_dataset_path("doors/full-v0")).exists()
        result = run_cli(commands["export minari"][0], tmp_path)
        assert result.returncode == 0, result.stderr
    document_count(
        "evaluate, viz, export minari",
        disk,
        {"tried": 3, "refused": 3, "kept": 0, "lost": "-"},
        f'each one line naming the output and exit 1 ("E/...: cannot be written ({reason})", '
        '"V.rrd: ...", "MINARI/doors/full-v0: the dataset cannot be written (...)" or "... '
        'needs about 1.4 MB, ... free"; a crash of the HDF5 writer, isolated in a forked '
        'child: "(the HDF5 writer died of SIGSEGV; ...)"); no temporary, lock or '
        "staging folder left, no report folder at all (evaluate's tables and plots staged, "
        "removed with the run), no .rrd, no dataset under the id (an export retried with room "
        "succeeds); it was a segfault (exit 139), exit 70 and the installed plotly file named",
    )


def test_an_export_killed_midway_blocks_no_retry(source, minari_home, tmp_path) -> None:
    """What a SIGKILL during `export minari` leaves (a staging folder of a dead process, the
    id itself untouched) is removed by the next export, which succeeds."""
    from recorders.minari_staging import STAGING_PREFIX

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    stale = minari_home.parent / f"{STAGING_PREFIX}{gone.stdout.strip()}-deadbeef"
    (stale / "doors" / "killed-v0" / "data").mkdir(parents=True)
    (stale / "doors" / "killed-v0" / "data" / "main_data.hdf5").write_bytes(b"half")
    result = run_cli(["export", "minari", source, "--dataset-id", "doors/killed-v0"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert not stale.exists() and dataset_folder("doors/killed-v0").is_dir()
    document_count(
        "export minari",
        "a retry after an export killed mid-write (its staging folder left by a dead process)",
        {"tried": 1, "refused": 0, "kept": 1, "lost": "-"},
        "the dataset is built under a staging root and renamed into place whole, so a kill "
        "leaves nothing under its id (it left a 0-episode dataset that blocked every retry); "
        "the next export removes the dead process's staging folder and succeeds",
    )


# -- metadata bounded and typed ----------------------------------------------------------------
def log_with_metadata(path: Path, **fields: str) -> Path:
    """The source's episodes under a metadata record whose entries `fields` replace (JSON
    text), its digest recomputed: what a forger with the format in hand writes."""
    from smarla_logs.logformat import metadata as recorded

    original = recorded.RecordingMetadata.to_record

    def forged(self):
        record = {k: v for k, v in original(self).items() if k != recorded.DIGEST_KEY}
        record.update(fields)
        return record | {recorded.DIGEST_KEY: recorded._digest(record)}

    recorded.RecordingMetadata.to_record = forged
    try:
        return write_log(path, EPISODES, state_dim=4)
    finally:
        recorded.RecordingMetadata.to_record = original


DEEP = 100_000
HOSTILE_METADATA = {
    "env_config nested 100,000 deep": {"env_config": '{"a":' * DEEP + "{}" + "}" * DEEP},
    "action_names a string": {"action_names": '"abc"'},
    "state_fields a number": {"state_fields": "4"},
    "action_names holding numbers": {"action_names": "[1, 2]"},
    "library_versions a list": {"library_versions": "[]"},
    "extra a string": {"extra": '"x"'},
    "a 5 MB env_config (over the 4 MiB record limit)": {
        "env_config": json.dumps({"x": "y" * 5_000_000})
    },
}


def test_hostile_log_metadata_is_refused_in_one_line(forest_file, tmp_path) -> None:
    tried = 0
    for number, (label, fields) in enumerate(HOSTILE_METADATA.items()):
        log = log_with_metadata(tmp_path / f"m{number}.mcap", **fields)
        commands = [["inspect", "--check", log]]
        if number == 0:  # the deep one through every door that reads a log (exit 70 before)
            commands += [
                ["train", log, "--out", tmp_path / "m.npz", "--model", "smarla", "--trees", "2"],
                ["replay", forest_file, log, "--out", tmp_path / "r"],
            ]
        for args in commands:
            result = run_cli(args, tmp_path)
            assert one_line_error(result), (label, result.stderr)
            assert str(log) in result.stderr and "metadata" in result.stderr, result.stderr
            tried += 1
    assert not (tmp_path / "m.npz").exists() and not (tmp_path / "r").exists()
    document_count(
        "every log reader (inspect, train, replay, ...)",
        "log metadata: " + ", ".join(HOSTILE_METADATA) + " (digest recomputed)",
        {"tried": tried, "refused": tried, "kept": 0, "lost": "-"},
        "each one line naming the log (\"LOG: metadata 'env_config' is unreadable (JSON nested "
        "over the 32 limit)\", \"... 'action_names' is a JSON str, not a list (a malformed "
        'log)", "its metadata record is 5000502 bytes, over the 4 MiB limit"), the record\'s '
        "length checked before a byte is copied; the metadata describes every episode, so the "
        "file is refused whole (it was exit 70, or every episode lost with exit 0)",
    )


def test_hostile_json_in_the_other_files(forest_file, minari_home, source, tmp_path) -> None:
    """The JSON a monitor file's header, a Minari dataset's smarla_recording and
    --env-config carry: nested 100,000 deep, each refused in one line."""
    from forge_monitors import arrays_of, rewrite

    from smarla_logs.base import bounded_json

    deep = "[" * DEEP + "]" * DEEP
    header, arrays = arrays_of(forest_file)
    forged = tmp_path / "deep.npz"
    rewrite(forged, deep, arrays)
    outcomes = [run_cli(["inspect", forged], tmp_path)]
    dataset_id = exported(source, "doors/deep-v0", tmp_path)
    metadata = dataset_folder(dataset_id) / "data" / "metadata.json"
    record = json.loads(metadata.read_text())
    record["smarla_recording"] = deep
    metadata.write_text(json.dumps(record))
    outcomes.append(run_cli(["import", "minari", dataset_id, "--out", tmp_path / "i"], tmp_path))
    env = ["record", "--env", "CartPole-v1", "--unsafe-when", "terminated", "--env-config"]
    config = '{"a":' * DEEP + "1" + "}" * DEEP
    outcomes.append(run_cli([*env, config, "--out", tmp_path / "o"], tmp_path))
    said = [
        f"{forged}: not a smarla monitor file (JSON nested",
        "smarla_recording",
        "--env-config: JSON nested",
    ]
    for result, words in zip(outcomes, said, strict=True):
        assert one_line_error(result) and words in result.stderr, result.stderr
    with pytest.raises(ValueError, match="over the 32 limit"):
        bounded_json.loads(deep)
    with pytest.raises(ValueError, match="bytes, over the"):
        bounded_json.loads(" " * (bounded_json.MAX_BYTES + 1))
    assert bounded_json.loads('{"a": [[1]]}') == {"a": [[1]]}
    document_count(
        "inspect, import minari, record",
        "JSON nested 100,000 deep as a monitor file's header, a dataset's smarla_recording, "
        "--env-config",
        {"tried": 3, "refused": 3, "kept": 0, "lost": "-"},
        "each one line naming the file or option (smarla_logs/base/bounded_json.py: size before "
        "parsing, depth as parsed, at most 32 levels)",
    )


# -- forged SMARLA forests: bounded like boosted models -----------------------------------------
@pytest.mark.slow  # ~10 s: three million-node chains built and compressed
def test_forged_forests_are_refused_fast(forest_file, source, tmp_path) -> None:
    """Consistent forgeries (checksum recomputed, every stated number agreeing): a
    1,000,001-node chain with training rows claimed to match, the same in a file from before
    forest_rows was recorded, a chain stating a false small depth, one over the node limit
    (from its npy header, unread), a permuted vocabulary. Each refused within seconds (the
    1,000,001-node chain made replay run past 300 s)."""
    import time

    from forge_monitors import arrays_of, chain_tree, rewrite

    from smarla_logs.base.errors import MonitorError
    from smarla_logs.monitors import load_monitor
    from smarla_logs.monitors.smarla.forest import MAX_TREE_NODES

    header, arrays = arrays_of(forest_file)
    assert header["forest_rows"] == 12  # what bounds its trees, recorded at fit

    def claimed(rows):
        def edit(h, a, n):
            chain_tree(a, n)
            h["info"]["train_on"] = "prefixes"
            if rows is None:
                h.pop("forest_rows")
            else:
                h["forest_rows"] = rows
            return h, a

        return edit

    def false_depth(h, a, n):
        h, a = claimed(1_000_000)(h, a, n)
        a["tree_max_depth"][0] = 3
        return h, a

    def permuted(h, a, _):
        a["vocabulary"] = a["vocabulary"][::-1].copy()
        return h, a

    forgeries = {
        "a 1,000,001-node chain, forest_rows 2,000,000 claimed": (claimed(2_000_000), 1_000_001),
        "the same chain in a file without forest_rows (an older file)": (claimed(None), 1_000_001),
        "a 10,001-node chain stating depth 3": (false_depth, 10_001),
        f"a chain of {MAX_TREE_NODES + 3:,} nodes (from its npy header)": (
            claimed(None),
            MAX_TREE_NODES + 3,
        ),
        "the vocabulary in reverse order": (permuted, 0),
    }
    said = {}
    for label, (edit, n) in forgeries.items():
        forged_header, forged_arrays = edit(json.loads(json.dumps(header)), dict(arrays), n)
        path = tmp_path / "forged.npz"
        rewrite(path, forged_header, forged_arrays)
        start = time.perf_counter()
        with pytest.raises(MonitorError) as caught:
            load_monitor(path)
        assert time.perf_counter() - start < 10, label
        said[label] = str(caught.value).split("malformed monitor file ")[-1]
    assert "deeper than the" in said["the same chain in a file without forest_rows (an older file)"]
    assert "not sorted" in said["the vocabulary in reverse order"]
    assert "deeper than its stated depth 3" in said["a 10,001-node chain stating depth 3"]
    replay = run_cli(["replay", path, source, "--out", tmp_path / "r"], tmp_path)
    assert one_line_error(replay)  # the same through the command
    monitor = load_monitor(forest_file)  # the genuine one: its online step walks at most
    online = monitor.online()  # trees x checked depth nodes per step
    corpus = load_corpus([source])
    for t in range(corpus.lengths[0]):
        online.step(corpus.q_values[t])
    assert max(monitor.ensemble.depth) <= monitor.n_states
    document_count(
        "replay, evaluate, viz, ... (any SMARLA monitor file)",
        "forged forests (checksum recomputed): " + "; ".join(forgeries),
        {"tried": len(forgeries), "refused": len(forgeries), "kept": 0, "lost": "-"},
        'each refused in one line within seconds ("a tree of stated depth 500000, deeper than '
        'the 64 levels a fit on these rows and features grows"; "tree 0: deeper than its '
        'stated depth 3"; "the vocabulary is not sorted and distinct"): a fit records its '
        "training rows (a tree of R rows: <= 2R - 1 nodes, depth <= R - 1; on presence "
        "features depth <= features; at most 1,048,576 nodes and 1,024 levels, the stated "
        "limit of older files); node counts checked from the npy headers, depths before any "
        "walk; the online step walks at most trees x depth",
    )


# -- outputs whole and alone (issue 42, item 2) ------------------------------------------------
@pytest.fixture(scope="module")
def test_log(tmp_path_factory) -> Path:
    """Episodes the forest never saw (its own are refused as test logs)."""
    path = tmp_path_factory.mktemp("test-log") / "test.mcap"
    write_log(path, [(500 + i, 4 + (i % 5), i % 3 == 0) for i in range(12)], state_dim=4)
    return path


def user_folder(folder: Path) -> dict[str, bytes]:
    """A folder of the user's own, with files of the names replay and evaluate write."""
    folder.mkdir(parents=True)
    files = {"decisions.csv": b"mine,1\n", "risk.parquet": b"not parquet", "notes.txt": b"x"}
    for name, data in files.items():
        (folder / name).write_bytes(data)
    return files


def held(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def only_this_run(folder: Path) -> bool:
    """Every file under `folder` is one its manifest lists (the run's own), and all of them."""
    from smarla_logs.io.staged_outputs import MANIFEST, read_manifest

    manifest = read_manifest(folder)
    on_disk = sorted(name for name in held(folder) if name != MANIFEST)
    return manifest is not None and manifest["files"] == on_disk


def beside(folder: Path) -> list[str]:
    """Locks and staging folders this package left beside or in `folder`."""
    return [p.name for p in [*folder.parent.iterdir(), *folder.rglob("*")]
            if ".smarla-" in p.name and p.name.endswith((".partial", ".old"))
            or p.name.endswith(".smarla.lock")]  # fmt: skip


def test_an_output_that_holds_anything_is_refused_or_replaced_whole(
    forest_file, source, test_log, tmp_path
) -> None:
    """Each verb that writes a folder or a monitor file, into a folder of the user's own
    files (and a file that exists): refused in one line naming it, with --overwrite too (the
    folder: its files are not the tool's), every file byte-identical; the verb's own earlier
    output, with --overwrite, replaced by this run's files alone (none stale)."""
    folder_commands = {
        "replay": ["replay", forest_file, test_log, "--csv"],
        "evaluate": ["evaluate", forest_file, test_log],
        "viz --pictures": ["viz", forest_file, test_log, "--out", "{}.rrd", "--pictures"],
        "compare": ["compare", source, "--test", test_log, "--seeds", "1"],
        "analyse": ["analyse", tmp_path],
    }
    file_commands = {
        "train": ["train", source, "--model", "smarla", "--d", "2", "--trees", "2"],
        "calibrate": ["calibrate", forest_file, test_log, "--false-alarm-rate", "0.25"],
        "viz": ["viz", forest_file, test_log],
    }
    tried = refused = 0
    for name, args in folder_commands.items():
        out = tmp_path / name.replace(" ", "_")
        files = user_folder(out)
        args = [str(a).format(out) for a in args]
        option = [] if "--pictures" in args else ["--out"]
        for overwrite in ([], ["--overwrite"]):
            result = run_cli([*args, *option, out, *overwrite], tmp_path)
            assert one_line_error(result), (name, result.stderr)
            said = f"error: {out}: holds files smarla did not write (decisions.csv, notes.txt, "
            assert said in result.stderr and "give --overwrite" not in result.stderr, result.stderr
            assert held(out) == files and not beside(out), name
            tried, refused = tried + 1, refused + 1
        if name in ("compare", "analyse"):  # the refusal is what is tested (their fits cost)
            continue
        shutil.rmtree(out)  # the user's files moved away, as the refusal says
        assert run_cli([*args, *option, out], tmp_path).returncode == 0, name
        (out / "decisions.csv").unlink(missing_ok=True)  # a file its manifest lists, missing
        result = run_cli([*args, *option, out, "--overwrite"], tmp_path)
        assert result.returncode == 0, (name, result.stderr)
        assert only_this_run(out) and "notes.txt" not in held(out), (name, sorted(held(out)))
        assert not beside(out), (name, beside(out))
        tried += 1
    for name, args in file_commands.items():
        out = tmp_path / f"{name}.{'rrd' if name == 'viz' else 'npz'}"
        out.write_bytes(b"the user's")
        result = run_cli([*args, "--out", out], tmp_path)
        assert one_line_error(result), (name, result.stderr)
        assert f"error: {out}: exists; give --overwrite" in result.stderr, result.stderr
        assert out.read_bytes() == b"the user's"
        result = run_cli([*args, "--out", out, "--overwrite"], tmp_path)
        assert result.returncode == 0 and out.read_bytes() != b"the user's", result.stderr
        assert not beside(out), (name, beside(out))
        tried, refused = tried + 1, refused + 1
    agent = tmp_path / "agent.zip"  # refused before its training (a real one takes minutes)
    agent.write_bytes(b"the user's")
    result = run_cli(["train-agent", "cartpole", "--out", agent], tmp_path)
    assert one_line_error(result) and "exists; give --overwrite" in result.stderr, result.stderr
    assert agent.read_bytes() == b"the user's" and not beside(agent)
    tried, refused = tried + 1, refused + 1
    document_count(
        "replay, evaluate, viz, compare, analyse, train, calibrate, train-agent",
        "an output folder holding a user's decisions.csv, risk.parquet and notes.txt (with and "
        "without --overwrite); the verb's own earlier output; a monitor, .rrd or agent zip "
        "file that exists",
        {"tried": tried, "refused": refused, "kept": tried - refused, "lost": "-"},
        'each one line naming it ("OUT: holds files smarla did not write (decisions.csv, '
        'notes.txt, risk.parquet); move them or choose another --out", with --overwrite too; '
        '"M.npz: exists; give --overwrite ..."), every file byte-identical; an earlier output '
        "of the verb's own replaced with --overwrite, the folder holding exactly the files its "
        "manifest (.smarla-output.json) lists (--overwrite deleted the user's folder too "
        "before issue 48)",
    )


def test_a_second_run_leaves_nothing_of_the_first(forest_file, test_log, tmp_path) -> None:
    """The mixes issue 42 found: risk.csv of a --csv replay beside a later replay's
    risk.parquet, risk/ of a --jobs 2 replay beside a one-process one's files, an evaluation
    file of another run beside this one's."""
    out = tmp_path / "r"
    runs = [
        (["replay", forest_file, test_log, "--csv"], "risk.csv"),
        (["replay", forest_file, test_log, "--jobs", "2"], "risk/00000-test.parquet"),
        (["evaluate", forest_file, test_log], "index.html"),
    ]
    tried = 0
    for first, (args, left) in enumerate(runs):
        result = run_cli([*args, "--out", out, *(["--overwrite"] if first else [])], tmp_path)
        assert result.returncode == 0, result.stderr
        assert left in held(out) and only_this_run(out), sorted(held(out))
        earlier = [name for _, name in runs[:first]]
        assert not set(earlier) & set(held(out)), sorted(held(out))
        tried += 1
    (out / "decision_table.csv").write_bytes(b"of another model")  # as an older version left
    result = run_cli([*runs[0][0], "--out", out, "--overwrite"], tmp_path)
    assert result.returncode == 0 and "decision_table.csv" not in held(out), sorted(held(out))
    document_count(
        "replay, evaluate",
        "one output folder written by a --csv replay, a --jobs 2 replay, an evaluate and a "
        "replay in turn (--overwrite), a stale decision_table.csv in it",
        {"tried": tried + 1, "refused": 0, "kept": tried + 1, "lost": "-"},
        "each run's folder holds its own files alone (its manifest's list): no risk.csv after "
        "the --csv run, no risk/ beside risk.parquet, no evaluation file of an earlier run (it "
        "was a stale 52,777-row risk.csv beside a 1,898-row risk.parquet, risk/ beside "
        "risk.parquet, another model's decision_table.csv)",
    )


def test_two_writers_of_one_output_cannot_both_succeed(forest_file, test_log, tmp_path) -> None:
    """A run writing an output holds its lock: a second one into the same folder or monitor
    file is refused, and after the first one, refused again without --overwrite."""
    from smarla_logs.io.staged_outputs import locked, output_folder

    out, monitor = tmp_path / "r", tmp_path / "m.npz"
    replay = ["replay", forest_file, test_log, "--out", out]
    train = ["train", test_log, "--out", monitor, "--model", "smarla", "--d", "2"]
    tried = 0
    with contextlib.suppress(RuntimeError), output_folder(out, verb="replay"):
        result = run_cli([*replay, "--overwrite"], tmp_path)
        assert one_line_error(result) and "another smarla run is writing it" in result.stderr
        tried += 1
        raise RuntimeError("the first run fails: it leaves nothing")
    assert not out.exists()
    with locked(monitor):
        result = run_cli([*train, "--trees", "2", "--overwrite"], tmp_path)
        assert one_line_error(result) and "another smarla run is writing it" in result.stderr
        tried += 1
    assert not monitor.exists()
    assert run_cli([*train, "--trees", "2"], tmp_path).returncode == 0
    result = run_cli([*train, "--trees", "3"], tmp_path)
    assert one_line_error(result) and "exists; give --overwrite" in result.stderr
    assert run_cli(replay, tmp_path).returncode == 0
    result = run_cli(replay, tmp_path)
    assert one_line_error(result) and "results of an earlier `smarla replay`" in result.stderr
    tried += 2
    document_count(
        "replay, train",
        "a second writer of one output folder or monitor file, while the first writes and after it",
        {"tried": tried, "refused": tried, "kept": 0, "lost": "-"},
        'refused in one line ("OUT: another smarla run is writing it; ...", an flock beside '
        "the output that a dead run's kernel releases; after it \"holds the results of an "
        'earlier `smarla replay`" / "exists" without --overwrite); it was two `train --out` '
        "on one file both exit 0, the last one winning",
    )


def test_a_failed_or_killed_run_leaves_no_result_and_blocks_no_retry(
    forest_file, test_log, tmp_path, monkeypatch
) -> None:
    """A write failing halfway (after risk.parquet, at decisions.csv): no folder, or the
    earlier results byte-identical with --overwrite; a killed run's staging folder and lock
    (planted as a SIGKILL leaves them): removed by the next run, which succeeds."""
    import errno

    from smarla_logs.pipeline import replay as verb

    out = tmp_path / "r"
    real = verb.write_output

    def failing(folder, name, data):
        if name == "decisions.csv":
            raise OSError(errno.ENOSPC, "No space left on device")
        real(folder, name, data)

    monkeypatch.setattr(verb, "write_output", failing)
    replay = ["replay", forest_file, test_log, "--out", out]
    result = run_cli(replay, tmp_path)
    assert one_line_error(result) and f"error: {out}" in result.stderr, result.stderr
    assert ".smarla-" not in result.stderr and not out.exists() and not beside(out)
    monkeypatch.setattr(verb, "write_output", real)
    assert run_cli(replay, tmp_path).returncode == 0
    before = held(out)
    monkeypatch.setattr(verb, "write_output", failing)
    assert one_line_error(run_cli([*replay, "--overwrite"], tmp_path))
    assert held(out) == before and not beside(out)
    monkeypatch.setattr(verb, "write_output", real)
    killed = tmp_path / ".r.smarla-999999.partial"  # what a SIGKILL of pid 999999 left
    (killed / "risk").mkdir(parents=True)
    (killed / "risk.parquet").write_bytes(b"half")
    (tmp_path / ".r.smarla.lock").write_bytes(b"")
    assert run_cli([*replay, "--overwrite"], tmp_path).returncode == 0
    assert not beside(out) and only_this_run(out)
    document_count(
        "replay",
        "a write failing halfway (ENOSPC at decisions.csv, after risk.parquet), into a new "
        "folder and over an earlier result; a killed run's staging folder and lock",
        {"tried": 3, "refused": 2, "kept": 1, "lost": "-"},
        "the failures one line naming the user's folder (not the staging folder), no folder "
        "made, an earlier result byte-identical; the next run removes a killed run's staging "
        "folder and lock and succeeds (the files are staged in .OUT.smarla-PID.partial beside "
        "the output and moved in whole, an atomic exchange where there was one)",
    )


@pytest.mark.slow  # a process of its own, killed
def test_a_replay_killed_midway_leaves_only_its_staging(forest_file, test_log, tmp_path) -> None:
    out = tmp_path / "r"
    stalled = (  # the replay stops after its first file, as a kill would catch it
        "import sys, time; from smarla_logs.pipeline import replay as r; real = r.write_output; "
        "r.write_output = lambda *a: (real(*a), time.sleep(600)); "
        "from smarla_logs.cli import main; main(sys.argv[1:])"
    )
    args = ["replay", str(forest_file), str(test_log), "--out", str(out)]
    process = subprocess.Popen([sys.executable, "-c", stalled, *args], stderr=subprocess.PIPE)
    try:
        for _ in range(600):
            if list(tmp_path.glob(".r.smarla-*.partial/risk.parquet")):
                break
            assert process.poll() is None, process.stderr.read()
            time.sleep(0.05)
        else:
            raise AssertionError("the replay never wrote its first file")
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait()
    assert not out.exists()  # only hidden staging beside it: nothing that looks like a result
    assert run_cli(args, tmp_path).returncode == 0 and not beside(out) and only_this_run(out)
    document_count(
        "replay",
        "SIGKILL after its first file",
        {"tried": 1, "refused": 0, "kept": 1, "lost": "-"},
        "no OUT folder, only .OUT.smarla-PID.partial and its lock beside it; the next replay "
        "removes both and succeeds",
    )


def test_overwrite_never_deletes_what_is_not_an_output(
    forest_file, test_log, tmp_path, monkeypatch
) -> None:
    """--overwrite of the working folder, one above it, the home folder, or a folder that
    holds the command's own logs or monitor, each by path and as a file:// URL, a log also
    through a link in another folder: refused, nothing deleted."""
    home = tmp_path / "home"
    for folder in ("logs", "monitors", "linked"):
        (home / "work" / folder).mkdir(parents=True)
    monkeypatch.setenv("HOME", str(home))
    logs = Path(shutil.copy(test_log, home / "work" / "logs" / "test.mcap"))
    monitor = Path(shutil.copy(forest_file, home / "work" / "monitors" / "monitor.npz"))
    (home / "work" / "linked" / "test.mcap").symlink_to(logs)
    work, url = home / "work", lambda path: f"file://{path}"
    cases = [  # (MONITOR, LOGS, --out, the working folder, what the refusal says)
        (monitor, logs, work, work, "is the working folder"),
        (monitor, logs, home, work, "is the working folder"),
        (monitor, logs, logs.parent, work, "holds"),
        (monitor, logs, monitor.parent, work, "holds"),
        (monitor, logs, home, tmp_path, "home folder"),
        (monitor, logs, url(home), tmp_path, "home folder"),
        (monitor, logs, url(work), work, "is the working folder"),
        (monitor, url(logs), logs.parent, work, f"holds {url(logs)}, an input"),
        (url(monitor), logs, monitor.parent, work, f"holds {url(monitor)}, an input"),
        (monitor, work / "linked", logs.parent, work, f"holds {work / 'linked' / 'test.mcap'}"),
    ]
    for given, read, target, where, said in cases:
        before = held(home)
        result = run_cli(["replay", given, read, "--out", target, "--overwrite"], where)
        assert one_line_error(result) and said in result.stderr, result.stderr
        assert held(home) == before
    document_count(
        "replay (every folder-writing verb)",
        "--overwrite of the working folder, its parent, the home folder, a folder holding the "
        "logs or the monitor; the home and working folders as file:// URLs, a log and a "
        "monitor given as file:// URLs, a logs folder holding a link to a log",
        {"tried": len(cases), "refused": len(cases), "kept": 0, "lost": "-"},
        'one line ("OUT: is the working folder, one above it or the home folder; --overwrite '
        'would delete it whole", "OUT: holds LOG, an input of this command"), nothing deleted '
        "(the URLs and the link deleted them before issue 48)",
    )


def test_reproduce_resumes_only_its_own_folder(tmp_path) -> None:
    """reproduce's folder is a cache it resumes: a folder of other files is refused before
    anything runs, with --overwrite too; another command's output is emptied with
    --overwrite; a killed reproduce's folder is resumed, its results gone until it ends."""
    from smarla_logs import api
    from smarla_logs.base.errors import OutputError
    from smarla_logs.io.staged_outputs import read_manifest, resumable_folder, write_manifest

    files = user_folder(tmp_path / "mine")
    for overwrite in (False, True):
        with pytest.raises(OutputError, match=r"holds files smarla did not write \(decisions"):
            api.reproduce(tmp_path / "mine", ["cartpole"], "tiny", overwrite=overwrite)
        assert held(tmp_path / "mine") == files
    other = tmp_path / "replayed"
    user_folder(other)
    write_manifest(other, "replay")  # another command's output: every file in its manifest
    with resumable_folder(other, verb="reproduce", overwrite=True, results=["results.md"]):
        assert sorted(p.name for p in other.iterdir()) == [".smarla-output.json"]
    run = tmp_path / "run"
    with contextlib.suppress(RuntimeError), resumable_folder(run, verb="reproduce",
                                                            results=["results.md"]):  # fmt: skip
        (run / "cartpole" / ".stages").mkdir(parents=True)
        raise RuntimeError("killed")
    assert read_manifest(run)["finished"] is None
    (run / "results.md").write_text("an earlier run's")
    with resumable_folder(run, verb="reproduce", results=["results.md"]):
        assert (run / "cartpole" / ".stages").is_dir() and not (run / "results.md").exists()
    assert read_manifest(run)["finished"] is not None
    document_count(
        "reproduce",
        "a folder of the user's files (with and without --overwrite); another command's "
        "output (--overwrite); a reproduce folder a kill left",
        {"tried": 4, "refused": 2, "kept": 2, "lost": "-"},
        "the user's folder refused in one line before anything runs, its files byte-identical; "
        "the other command's output emptied; the killed run's stages resumed, its results.md "
        "gone until the run ends",
    )


def test_export_replaces_a_dataset_only_with_overwrite(source, minari_home, tmp_path) -> None:
    args = ["export", "minari", source, "--dataset-id", "doors/again-v0"]
    exported(source, "doors/again-v0", tmp_path)
    before = held(dataset_folder("doors/again-v0"))
    result = run_cli(args, tmp_path)
    assert one_line_error(result) and "give --overwrite to replace it" in result.stderr
    assert held(dataset_folder("doors/again-v0")) == before
    result = run_cli([*args, "--overwrite"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert "12 episodes" in result.stdout and not left_behind(minari_home.parent)
    document_count(
        "export minari",
        "a dataset id that exists",
        {"tried": 2, "refused": 1, "kept": 1, "lost": "-"},
        "refused in one line without --overwrite (the dataset untouched); with it the new "
        "dataset staged and swapped in whole",
    )


def test_an_output_that_cannot_be_moved_is_staged_inside_it(
    forest_file, test_log, tmp_path, monkeypatch
) -> None:
    """A mount point (or a folder whose parent the user cannot write) cannot be renamed: it
    is staged inside itself, and kept, its earlier files replaced."""
    from smarla_logs.io import staged_outputs

    out = tmp_path / "mount"
    replay = ["replay", forest_file, test_log, "--out", out]
    assert run_cli([*replay, "--csv"], tmp_path).returncode == 0  # an earlier output of its own
    inode = out.stat().st_ino
    monkeypatch.setattr(staged_outputs, "_staged_inside", lambda folder: folder == out)
    result = run_cli([*replay, "--overwrite"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert out.stat().st_ino == inode and only_this_run(out) and not beside(out)
    assert "risk.csv" not in held(out)


def test_a_url_output_is_refused_when_held_and_emptied_when_a_run_fails(
    forest_file, source, test_log, tmp_path
) -> None:
    """A URL (replayed by file, written in place: a store renames no folder): a refused run's
    partitions removed; one holding anything refused unless --overwrite."""
    folder = tmp_path / "store"
    url = f"file://{folder}"
    result = run_cli(["replay", forest_file, source, "--out", url], tmp_path)  # its own episodes
    assert one_line_error(result) and "training" in result.stderr, result.stderr
    assert not folder.exists() or not list(folder.rglob("*")), list(folder.rglob("*"))
    assert run_cli(["replay", forest_file, test_log, "--out", url], tmp_path).returncode == 0
    before = held(folder)
    assert "risk/00000-test.parquet" in before and only_this_run(folder)
    result = run_cli(["replay", forest_file, test_log, "--out", url], tmp_path)
    assert one_line_error(result) and "give --overwrite" in result.stderr, result.stderr
    assert held(folder) == before
    document_count(
        "replay into a URL",
        "a run refused after its tasks wrote (its training episodes); a URL holding results",
        {"tried": 2, "refused": 2, "kept": 0, "lost": "-"},
        "one line each; the refused run's risk/ partitions removed (a URL is written in place, "
        "not staged); the results byte-identical",
    )


# -- nothing in a file chooses code (issue 48, item 1) -----------------------------------------
MODULE_NAMES = ("zzevil:CASE", "os:abort", "sys:exit", "signal:pause", "faulthandler:_sigsegv")
ZZEVIL = 'import pathlib\npathlib.Path("IMPORTED").write_text("zzevil.py ran")\nCASE = None\n'
IN_ONE_PROCESS = """
import json, os, sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from cli_run import run_cli
for args in json.loads(sys.argv[2]):
    result = run_cli(args, Path.cwd())
    print(json.dumps([args, result.returncode, result.stdout, result.stderr]), flush=True)
print(json.dumps(["after", "zzevil" in sys.modules, os.getcwd() in sys.path]), flush=True)
"""


def module_named_metadata(case: str, format_version: str | None = None):
    """A log's metadata whose every string names a module: `case` the case, the rest the
    others (the env id, the agent, the actions, the state fields, the rule, in the JSON)."""
    from dataclasses import replace

    from smarla_logs.logformat import RecordingMetadata

    a, b, c, d = (name for name in MODULE_NAMES if name != case)
    meta = RecordingMetadata(
        case=case,
        env_id=a,
        env_config={"entry_point": b, "case": case},
        agent_name=c,
        agent_sha256="0" * 64,
        action_names=(a, b),
        state_fields=(a, b, c, d),
        safety_rule=d,
        step_seconds=0.1,
        library_versions={name.partition(":")[0]: name for name in MODULE_NAMES},
        extra={"case": case, "plugin": a, "agent": b},
    )
    return meta if format_version is None else replace(meta, format_version=format_version)


def module_named_log(path: Path, episodes, case: str, format_version: str | None = None) -> Path:
    import synthetic

    original = synthetic.metadata
    synthetic.metadata = lambda *_, **__: module_named_metadata(case, format_version)
    try:
        return write_log(path, episodes, state_dim=4)
    finally:
        synthetic.metadata = original


def test_a_case_read_from_a_file_is_looked_up_never_imported(tmp_path, monkeypatch) -> None:
    """The lookups a name from a file goes through, in this process: the overlay's layout, the
    case registry's file lookup, viz's 1.0 scene plug-in; zzevil.py importable (its folder on
    sys.path) and never run. `module:CASE` from the command line still imports (documented)."""
    from recorders.cases import get_case, registered_case
    from smarla_logs.base.errors import RecordingError
    from smarla_logs.pipeline.replay.overlay import case_layout
    from smarla_logs.viz.episodes import _case_drawing

    (tmp_path / "zzevil.py").write_text(ZZEVIL)
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    path_before = list(sys.path)
    for name in ("zzevil:CASE", "zzevil", "ZZ-evil:CASE"):
        assert registered_case(name) is None and case_layout(name) is None
        assert _case_drawing(name) is None
    assert "zzevil" not in sys.modules and not (tmp_path / "IMPORTED").exists()
    assert sys.path == path_before
    assert registered_case("Cart_Pole").name == "cartpole" and case_layout("cartpole")
    assert get_case("cartpole").name == "cartpole"
    with pytest.raises(RecordingError, match="is a NoneType, not a CaseStudy"):
        get_case("zzevil:CASE")  # typed by a user: imported, as your-own-environment.md says
    assert (tmp_path / "IMPORTED").exists()
    del sys.modules["zzevil"]  # sys.path is restored by monkeypatch


@pytest.mark.slow  # a subprocess: fits, replays, evaluates and renders five small cases (~10 s)
def test_logs_and_monitors_whose_strings_name_modules(tmp_path) -> None:
    """Logs whose every metadata string names a module (`zzevil:CASE` with a zzevil.py in the
    working folder that leaves a file when imported, `os:abort`, `sys:exit`, `signal:pause`,
    `faulthandler:_sigsegv`), 1.3 and 1.0, and monitor files whose model or format names
    one, through the commands, in one process of their own with a timeout (an abort, a
    crash or a hang fails the test, not the suite): nothing imported, every run ends as
    it would for any other name, its outputs written."""
    from forge_monitors import arrays_of, rewrite

    from smarla_logs.monitors.smarla import SafetyMonitor

    (tmp_path / "zzevil.py").write_text(ZZEVIL)
    train = [(100 + i, 4 + (i % 5), i % 3 == 0) for i in range(12)]
    test = [(200 + i, 4 + (i % 5), i % 3 == 0) for i in range(6)]
    commands, refusals = [], []
    for number, case in enumerate(MODULE_NAMES):
        fitted = module_named_log(tmp_path / f"train{number}.mcap", train, case)
        monitor = tmp_path / f"monitor{number}.npz"
        SafetyMonitor.fit(load_corpus([fitted]), d=2.0, trees=3, holdout=0).save(monitor)
        log = module_named_log(tmp_path / f"log{number}.mcap", test, case)
        old = module_named_log(tmp_path / f"old{number}.mcap", test, case, format_version="1")
        commands += [
            ["replay", monitor, log, "--overlay", "--out", tmp_path / f"replay{number}"],
            ["viz", monitor, old, "--out", tmp_path / f"old{number}.rrd"],
        ]
        if number == 0:  # the one importable from the working folder through every door
            commands += [
                ["viz", monitor, log, "--out", tmp_path / "viz0.rrd"],
                ["evaluate", monitor, log, "--out", tmp_path / "evaluate0"],
                ["inspect", log],
                ["inspect", monitor],
            ]
            header, arrays = arrays_of(monitor)
            for field in ("model", "format"):
                for name in MODULE_NAMES:
                    forged = json.loads(json.dumps(header))
                    (forged["info"] if field == "model" else forged)[field] = name
                    path = tmp_path / f"forged-{field}-{len(refusals)}.npz"
                    rewrite(path, forged, arrays)
                    out = tmp_path / f"refused-{len(refusals)}"
                    refusals += [["inspect", path], ["replay", path, log, "--out", out]]
    run = subprocess.run(
        [sys.executable, "-c", IN_ONE_PROCESS, str(TESTS),
         json.dumps([[str(a) for a in args] for args in commands + refusals])],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, (run.returncode, run.stdout[-2000:], run.stderr[-2000:])
    *results, after = [json.loads(line) for line in run.stdout.splitlines()]
    assert after == ["after", False, False], after  # nothing imported, no folder on sys.path
    assert not (tmp_path / "IMPORTED").exists()
    assert len(results) == len(commands) + len(refusals)
    for args, code, stdout, stderr in results[: len(commands)]:
        assert code == 0, (args, stderr)
        if args[0] == "replay":
            out = Path(args[-1])
            assert {"risk.mcap", "foxglove-layout.json", "decisions.csv"} <= set(
                p.name for p in out.iterdir()
            ), args
            layout = json.loads((out / "foxglove-layout.json").read_text())
            assert {"3D!scene", "Plot!risk", "Plot!state"} <= set(layout["configById"]), args
            assert " ".join(stderr.split()).count("is no registered case") == 1, stderr
        elif args[0] == "viz":
            assert Path(args[-1]).stat().st_size > 0 and "wrote" in stdout, args
        elif args[0] == "evaluate":
            assert (Path(args[-1]) / "summary.json").exists(), args
        else:
            assert MODULE_NAMES[0] in stdout, (args, stdout)  # the log's case, as text
    for args, code, _, stderr in results[len(commands) :]:
        assert code == 1 and len(stderr.strip().splitlines()) == 1, (args, stderr)
        assert "unknown monitor" in stderr, stderr
        assert not Path(args[-1]).is_dir(), args
    document_count(
        "replay --overlay, viz, evaluate, inspect",
        "logs whose every metadata string names a module (`zzevil:CASE`, a zzevil.py in the "
        "working folder; `os:abort`, `sys:exit`, `signal:pause`, `faulthandler:_sigsegv`), "
        "1.3 and 1.0; monitor files whose model or format names one",
        {"tried": len(results), "refused": len(refusals), "kept": len(commands), "lost": "-"},
        "nothing imported (zzevil.py never ran; the working folder never put on sys.path): a "
        "name in a file is looked up among the registered plug-ins only; the logs replayed "
        "(risk.mcap, the layout made from the logs' names, one warning line), rendered, "
        "evaluated and inspected, exit 0; a model or format no plug-in registers refused in "
        "one line (replay --overlay ran zzevil.py, exited 134 on `os:abort`, 139 on "
        "`faulthandler:_sigsegv`, 0 with no output on `sys:exit`, and hung on `signal:pause`)",
    )


# -- new doors, the fault suite (issue 48, item 6) ---------------------------------------------
START_TIMES = {  # what --start-time and SOURCE_DATE_EPOCH are given: each refused in one line
    "²": "a superscript digit (str.isdigit() takes it, int() does not)",
    "١٢٣": "Arabic-Indic digits",
    "1" * 5000: "5,000 digits (over Python's integer-string limit)",
    "9223372037": "the first second past 2^63 ns",
    "-5": "a negative number",
    "1e9": "a float",
    "0x10": "hexadecimal",
    "": "nothing",
    "soon": "a word",
    "2026-12-23T12:00:00": "an ISO time without its zone",
    "1969-12-31T23:59:59.5Z": "half a second before 1970",
    "2554-07-21T23:34:34Z": "past 2^63 ns",
}


def test_start_times_other_than_an_integer_or_an_iso_time_are_refused(tmp_path) -> None:
    out = tmp_path / "out"
    refused = 0
    for given in START_TIMES:
        args = ["record", "cartpole", "--episodes", "1", "--out", out]
        result = run_cli([*args, "--start-time", given], tmp_path)
        assert result.returncode == 2, (given[:40], result.stderr)
        assert "Invalid value for '--start-time'" in result.stderr, result.stderr
        assert "internal error" not in result.stderr and "Traceback" not in result.stderr
        refused += 1
        if not given:  # an empty SOURCE_DATE_EPOCH is unset (the convention): now
            continue
        with pytest.MonkeyPatch.context() as patch:
            patch.setenv("SOURCE_DATE_EPOCH", given)
            result = run_cli(args, tmp_path)
        assert one_line_error(result), (given[:40], result.stderr)
        assert "SOURCE_DATE_EPOCH" in result.stderr, result.stderr
        refused += 1
    assert not out.exists()
    document_count(
        "record",
        "--start-time and SOURCE_DATE_EPOCH: " + ", ".join(START_TIMES.values()),
        {"tried": refused, "refused": refused, "kept": 0, "lost": "-"},
        "each refused in one line before anything is recorded (--start-time as a usage error, "
        "exit 2: \"--start-time '²': give seconds since 1970 or an ISO 8601 time ...; seconds "
        'are plain digits 0-9", "... out of range"; SOURCE_DATE_EPOCH exit 1), ASCII digits '
        "only and their count bounded before int() reads them (nothing given: --start-time "
        "only, an empty SOURCE_DATE_EPOCH being unset); '²' and 5,000 digits were exit 70, an "
        "internal error",
    )


def risk_messages(path: Path) -> int:
    from mcap.reader import make_reader

    with open(path, "rb") as stream:
        return sum(1 for _ in make_reader(stream).iter_messages(topics=["/smarla/risk"]))


@pytest.mark.slow  # ~30 s: every generated damaged source replayed with its overlay
def test_the_overlay_reads_damaged_sources_as_replay_does(source, forest_file, tmp_path) -> None:
    counts = {"tried": 0, "refused": 0, "kept": 0}
    lost = uncounted = 0
    codes = set()
    for number, folder, damaged, expected in damaged_cases(source, 48, tmp_path):
        out = folder / "out"
        args = ["replay", forest_file, damaged, "--out", out, "--overlay"]
        result = run_cli([*args, "--allow-training-episodes"], folder)
        counts["tried"] += 1
        assert "internal error" not in result.stderr and "Traceback" not in result.stderr
        if expected == 1 or not readable_episodes(damaged):  # refused, nothing written
            assert one_line_error(result), (number, result.stderr)
            assert not out.exists()
            counts["refused"] += 1
            continue
        assert result.returncode == 0, (number, expected, result.stderr)
        _, columns, report = read_log(damaged)
        assert risk_messages(out / "risk.mcap") == int(columns.offsets[-1])  # every step read
        said = [line for line in result.stderr.splitlines() if f"{damaged}: damaged: " in line]
        assert len(said) == (1 if expected else 0), (number, result.stderr)  # once, one line
        if expected:  # --strict: stopped, as inspect --check exits, nothing written
            again = ["replay", forest_file, damaged, "--out", folder / "strict", "--overlay"]
            strict = run_cli([*again, "--allow-training-episodes", "--strict"], folder)
            assert strict.returncode == expected, (number, strict.stderr)
            assert not (folder / "strict").exists()
            codes.add(expected)
        lost += len(report.lost)
        uncounted += int(report.loss_uncounted)
        counts["kept"] += 1
    assert counts["refused"] and counts["kept"] and codes == {2, 3}, codes
    document_count(
        "replay --overlay",
        "a source log as written, and damaged (generated, as for annotate)",
        {**counts, "lost": lost_text(lost, uncounted)},
        OVERLAY_HAPPENED,
    )


OVERLAY_HAPPENED = (
    "the overlay reads its source through the reader's own recovering walk (its steps' times "
    "and the channels the layout checks), so a damaged source is read as replay reads it: "
    "sources with no readable episode refused (one line), every other replayed with one "
    "/smarla/risk message per readable step, exit 0 and one warning line per damaged source "
    "(episodes read, lost, whether more may be lost; in the manifest too), and with --strict "
    "stopped with the exit `inspect --check` gives it (seen: 2, 3), nothing written (a source "
    "cut mid-chunk was exit 70, RecordLengthLimitExceeded from mcap's seeking reader)"
)


def step_chunk(payload_bytes: int) -> bytes:
    """A chunk record holding `payload_bytes` of /smarla/step messages (channel 2 of the
    synthetic logs), zstd-compressed, its CRC right."""
    import struct
    import zlib

    import zstandard

    from smarla_logs.logformat.schema import Step

    def message(t: int) -> bytes:
        step = Step(episode_id=9, t=t, state=[0.0] * 4, action=0, q_values=[0.0, 0.0])
        body = struct.pack("<HIQQ", 2, t, t, t) + step.SerializeToString()
        return struct.pack("<BQ", 0x05, len(body)) + body

    block = b"".join(message(t) for t in range(3000))
    raw = block * (payload_bytes // len(block))
    return zero_chunk(raw, zstandard.ZstdCompressor(level=3).compress(raw), zlib.crc32(raw))


def zero_chunk(raw: bytes, compressed: bytes, crc: int, start: int = 0) -> bytes:
    import struct

    body = struct.pack("<QQQII", start, start, len(raw), crc, 4) + b"zstd"
    body += struct.pack("<Q", len(compressed)) + compressed
    return struct.pack("<BQ", 0x06, len(body)) + body


def test_a_chunk_costs_time_bounded_by_the_file_it_is_in(source, tmp_path) -> None:
    import zlib

    import zstandard

    from smarla_logs.logformat.recovery import MAX_EXPANSION

    data = source.read_bytes()
    chunks = [(start, end) for opcode, start, end in record_spans(data) if opcode == 0x06]
    start, end = chunks[1]
    zeros = bytes(9 * 116_508)  # 1 MiB of empty records (opcode 0, length 0)
    packed, crc = zstandard.ZstdCompressor().compress(zeros), zlib.crc32(zeros)
    files = {  # the bomb in the source's second chunk's place
        "one 64 MiB chunk of step records, CRC right": step_chunk(64 << 20),
        "400 chunks of 1 MiB of empty records each (no two alike), CRCs right": b"".join(
            zero_chunk(zeros, packed, crc, start=i) for i in range(400)
        ),
    }
    said = []
    for number, (what, bomb) in enumerate(files.items()):
        path = tmp_path / f"bomb{number}.mcap"
        path.write_bytes(data[:start] + bomb + data[end:])
        began = time.perf_counter()
        result = run_cli(["inspect", "--check", path], tmp_path)
        took = time.perf_counter() - began
        assert result.returncode == 3 and "internal error" not in result.stderr, result.stderr
        assert took < 5, (what, took)  # `smarla inspect --check` was 7.4 s and 35 s
        _, columns, report = read_log(path)
        assert any("not decompressed" in problem for problem in report.problems), report.problems
        assert len(columns.episode_id) == len(EPISODES) - 1, what
        said.append(f"{len(data[:start] + bomb + data[end:]) >> 10} KiB")
    document_count(
        "every log reader (inspect, train, replay, ...)",
        "a file whose chunks decompress to far more than it holds, CRCs right: one 64 MiB "
        "chunk of step records, 400 distinct chunks of 1 MiB of empty records (files of "
        f"{' and '.join(said)})",
        {"tried": len(files), "refused": 0, "kept": len(files), "lost": "1 episode each"},
        "the work of a read is bounded by the file's size as its memory is by the declared "
        f"sizes: a file decompresses to at most {MAX_EXPANSION} times its bytes (8 MiB for a "
        "small one; the shipped logs expand 1.8-4.5 times), each chunk's declared size counted "
        "before it is decompressed; a chunk past that is skipped undecompressed and its "
        'episode listed lost ("... (a decompression bomb?); not decompressed"), `inspect '
        "--check` exit 3 (`smarla inspect --check`: 1.8 s and 2.5 s with start-up; it was "
        "7.4 s and 850 MB for the first, 35 s for the second, every read)",
    )


@pytest.fixture
def mounted_minari(tmp_path, monkeypatch) -> Path:
    import minari  # noqa: F401 - the minari extra

    root = tmp_path / "mnt" / "minari"
    root.parent.mkdir()
    with small_tmpfs(root, "size=16m"):
        monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
        yield root


def test_export_into_a_mount_point(source, mounted_minari, tmp_path) -> None:
    from recorders.minari_staging import STAGING_PREFIX

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    stale = mounted_minari / f"{STAGING_PREFIX}{gone.stdout.strip()}-deadbeef"
    (stale / "doors").mkdir(parents=True)  # a killed export's, inside the root
    result = run_cli(["export", "minari", source, "--dataset-id", "doors/mount-v0"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert (mounted_minari / "doors" / "mount-v0" / "data").is_dir()
    assert not left_behind(mounted_minari) and not left_behind(tmp_path / "mnt")
    result = run_cli(["import", "minari", "doors/mount-v0", "--out", tmp_path / "back"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert same_episodes(load_corpus([tmp_path / "back"]), load_corpus([source]))
    document_count(
        "export minari",
        "MINARI_DATASETS_PATH a mount point (a tmpfs of its own), a killed export's staging "
        "folder inside it",
        {"tried": 1, "refused": 0, "kept": 1, "lost": "-"},
        "exported, and imported back with the same episodes: the dataset is staged inside the "
        "datasets root (a hidden folder, which Minari's listing skips), so the rename never "
        'crosses devices (it was "the dataset cannot be written (Invalid cross-device link)" '
        "with room to spare); the dead process's staging folder removed",
    )


def test_a_monitor_file_whose_episode_record_is_emptied_is_damaged(
    forest_file, source, tmp_path
) -> None:
    from forge_monitors import arrays_of, rewrite

    from smarla_logs.monitors.seen_episodes import RECORD_MARK

    def emptied(header):
        header["info"]["episode_digests"] = ""

    def removed(header):
        del header["info"]["episode_digests"]

    def emptied_unmarked(header):
        header["info"]["episode_digests"] = ""
        del header[RECORD_MARK]

    def removed_unmarked(header):  # what an old file is: the guard cannot tell (its warning)
        del header["info"]["episode_digests"], header[RECORD_MARK]

    forgeries = [emptied, removed, emptied_unmarked, removed_unmarked]
    refused = 0
    for forge in forgeries:
        header, arrays = arrays_of(forest_file)
        forge(header)
        path = tmp_path / f"{forge.__name__}.npz"
        rewrite(path, header, arrays)
        for verb in (["replay", path, source, "--out", tmp_path / forge.__name__],
                     ["check", path, source]):  # fmt: skip
            result = run_cli(verb, tmp_path)
            if forge is removed_unmarked:
                assert result.returncode in (0, 4, 5), result.stderr
                assert "cannot be checked" in " ".join((result.stdout + result.stderr).split())
                continue
            assert one_line_error(result), result.stderr
            assert "malformed monitor file" in result.stderr and "guard" in result.stderr
            refused += 1
    document_count(
        "replay, evaluate, check, ... (any monitor file)",
        "the record of the episodes a monitor was fitted on (episode_digests) emptied or "
        "removed, with and without the header's mark that the fit wrote one (checksum "
        "recomputed), each replayed and checked on its own training log",
        {
            "tried": 2 * len(forgeries),
            "refused": refused,
            "kept": 2 * len(forgeries) - refused,
            "lost": "-",
        },  # fmt: skip
        "a fit marks its file (`episode_record`): a marked file without the record, or any "
        "file whose record holds no episode where it was fitted on some, refused in one line "
        '("malformed monitor file (episode_digests records no episode, where it was fitted '
        'on 12: ..."; they judged their own training episodes as new, exit 0); a file with '
        "neither record nor mark reads as one written before digests were kept: replayed "
        "with the warning that they cannot be checked. The guard cannot see episodes whose "
        "Q-values or states were rewritten (re-annotated with the same agent, Q within 1e-5): "
        "a digest is of the exact values",
    )


@pytest.mark.slow  # ~30 s: ten verbs on three damaged logs, then each with --strict
def test_every_verb_that_reads_logs_says_what_it_could_not_read(tmp_path) -> None:
    """tests/test_damaged_inputs.py's cases, counted: each verb given a log cut mid-file, one
    with a chunk damaged, one with its summary damaged (issue 48, item 2)."""
    from test_damaged_inputs import INSPECT_EXIT, damage_lines, log_of, prepare, verbs

    folder = prepare(tmp_path)
    tried = kept = refused = 0
    names = set()
    for how, expected in INSPECT_EXIT.items():
        for verb, (args, _) in verbs(folder, how).items():
            names.add(verb)
            log = log_of(folder, how, verb)
            result = run_cli(args, folder)
            assert result.returncode in ((0, 4, 5) if verb == "check" else (0,)), result.stderr
            assert len(damage_lines(result.stderr, log)) == 1, (verb, how, result.stderr)
            strict = [str(a).replace(f"{how}/out", f"{how}/strict") for a in args]
            stopped = run_cli([*strict, "--strict"], folder)
            assert stopped.returncode == expected, (verb, how, stopped.stderr)
            assert "internal error" not in result.stderr + stopped.stderr
            tried, kept, refused = tried + 2, kept + 1, refused + 1
    document_count(
        ", ".join(sorted(names)),
        "a log cut mid-file (a killed recording: no summary), one with a chunk damaged (its "
        "episode lost, counted), one with its summary damaged (none lost, nothing counts), each "
        "verb as given and with --strict",
        {"tried": tried, "refused": refused, "kept": kept, "lost": "-"},
        "as given: the episodes the file holds used, exit as before (check by its verdict), "
        'and each damaged file said once in one line ("LOG: damaged: N episode(s) read; the '
        "file ends without its summary (a killed recording or a cut file): episodes may be "
        'lost, how many is unknown") on the terminal, in --json, summary.json, the pages and '
        "the output's manifest (.smarla-output.json `warnings`); with --strict refused in one "
        "line, nothing written, exit as `inspect --check` (3 cut or chunk, 2 summary); the cut "
        "log was replayed, evaluated and checked in silence, its warnings []",
    )
