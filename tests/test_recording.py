"""Rerun recordings (--rerun FILE.rrd) of a monitored run and of a review, read back with rerun's own RRD reader.

The monitor runs on the symbolic bartending world (milliseconds; a subclass draws a small frame per tick so
there are camera images); the review on the imported folder fixture with a stub model.
"""

from __future__ import annotations

import io
import json
import sys
from collections import defaultdict

import numpy as np
import pytest

rr = pytest.importorskip("rerun")

from conditionnet.cli import main  # noqa: E402
from conditionnet.datasets import Dataset  # noqa: E402
from conditionnet.datasets.format import CONDITION_CLASSES  # noqa: E402
from conditionnet.importers import import_dataset  # noqa: E402
from conditionnet.monitor.monitor import MonitorConfig  # noqa: E402
from conditionnet.monitor.recording import entity, recording_path  # noqa: E402
from conditionnet.monitor.review import review_dataset, write_review  # noqa: E402
from conditionnet.monitor.runner import run_scenario  # noqa: E402
from conditionnet.monitor.world import SymbolicBartending  # noqa: E402
from fixtures_import import make_folder  # noqa: E402


def read_rrd(path) -> dict[str, list[tuple[int | None, dict]]]:
    """entity path -> [(frame, {column: value})] of every row in the file's recording, in frame order."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1  # the data and its default layout
    rows: dict[str, list[tuple[int | None, dict]]] = defaultdict(list)
    for chunk in reader.stream().collect().stream():
        batch = chunk.to_record_batch()
        # log_time is a nanosecond timestamp pyarrow cannot turn into a datetime without pandas
        cols = {n: batch.column(n).to_pylist() for n in batch.schema.names if n != "log_time"}
        for i in range(chunk.num_rows):
            row = {k: v[i] for k, v in cols.items()}
            rows[chunk.entity_path].append((row.get("frame"), row))
    for values in rows.values():
        values.sort(key=lambda r: -1 if r[0] is None else r[0])  # static rows first; stable within a frame
    return rows


def texts(rows, path: str, column: str = "TextLog:text") -> list[tuple[int, str]]:
    return [(f, r[column][0]) for f, r in rows.get(path, []) if f is not None]


def scalars(rows, path: str) -> dict[int, float]:
    return {f: r["Scalars:scalars"][0] for f, r in rows.get(path, []) if f is not None}


class CameraWorld(SymbolicBartending):
    """The symbolic world with a camera: a 24x32 frame whose red channel is the tick (mod 256)."""

    def render(self):
        image = np.zeros((24, 32, 3), np.uint8)
        image[..., 0] = self.ticks % 256
        image[..., 1] = 60
        return image


def test_monitor_recording_holds_frames_probabilities_phases_anomalies_and_the_running_node(tmp_path):
    rrd = tmp_path / "rec" / "cloth.rrd"
    res = run_scenario(
        None, "cloth_grasp_fail", tmp_path / "out", oracle=True, world=CameraWorld(), video=False, timeline=False,
        config=MonitorConfig(latency_s=0.0), rerun=rrd,
    )  # fmt: skip
    assert res.passed and res.files["rerun"] == str(rrd)
    events = [json.loads(line) for line in (tmp_path / "out" / "events.jsonl").read_text().splitlines()]
    rows = read_rrd(rrd)
    actions = list(SymbolicBartending().actions)
    probs = {a: [entity("probs", a, c) for c in CONDITION_CLASSES] for a in actions}
    expected = {"/camera", "/mismatches", "/tree/node", "/events/phase", "/events/anomaly", "/events/perturbation"}
    expected |= {"/events/tree"} | {"/" + p for ps in probs.values() for p in ps}
    assert expected <= set(rows)

    # one JPEG per tick, decoding to the frame the world drew at that tick
    from PIL import Image

    camera = [(f, r) for f, r in rows["/camera"] if f is not None]
    assert [f for f, _ in camera] == list(range(res.frames))
    assert all(r["EncodedImage:media_type"] == ["image/jpeg"] for _, r in camera)
    for f, r in (camera[5], camera[-1]):
        pixels = np.asarray(Image.open(io.BytesIO(bytes(r["EncodedImage:blob"][0]))))
        assert pixels.shape == (24, 32, 3) and abs(int(pixels[..., 0].mean()) - f % 256) <= 2

    # every evaluated frame's probabilities, at its capture frame, as events.jsonl has them
    results = [r for e in events for r in e["results"] if "probs" in r]
    assert results
    for a in actions:
        for k, path in enumerate(probs[a]):
            assert scalars(rows, "/" + path) == {r["frame"]: pytest.approx(r["probs"][a][k]) for r in results}
    judged = {r["frame"]: r["mismatches"] for r in results if r["expected"] is not None}
    assert scalars(rows, "/mismatches") == judged and max(judged.values()) >= 8

    # the anomaly at the frame that fired, with the tree's decision; the perturbation that caused it
    (anomaly,) = res.anomalies
    logged = texts(rows, "/events/anomaly")
    assert [f for f, _ in logged] == [anomaly["frame"]]
    assert logged[0][1].startswith("effect failed: pick up cloth") and anomaly["decision"] in logged[0][1]
    assert [f for f, _ in texts(rows, "/events/perturbation")] == [e["frame"] for e in events if e["perturbation"]]

    # the running node whenever it changes: replaying the logged changes gives the node of every tick
    changes = dict(texts(rows, "/tree/node", "TextDocument:text"))
    node = None
    for e in events:
        node = changes.get(e["frame"], node)
        assert node == e["node"], e["frame"]
    assert changes[anomaly["tick"]] == "Approach cloth"  # the recovery starts on the tick of the decision

    # phases as events: the failed attempt's effect phase, then the recovery's approach
    phases = [t for _, t in texts(rows, "/events/phase")]
    failed = f"pick up cloth: post (attempt {anomaly['attempt']})"
    assert phases[phases.index(failed) + 1] == f"pick up cloth: pre (attempt {anomaly['attempt'] + 1}, re-grasp cloth)"
    assert texts(rows, "/events/tree")


def test_one_option_for_several_runs_names_a_file_per_run(tmp_path):
    assert recording_path(tmp_path / "r.rrd", None) == tmp_path / "r.rrd"
    assert recording_path(tmp_path / "r.rrd", "seed-3") == tmp_path / "r-seed-3.rrd"
    assert recording_path(recording_path(tmp_path / "r.rrd", "seed-3"), "ep/1 a") == tmp_path / "r-seed-3-ep_1_a.rrd"


class Shade:
    """P(effect) high on every frame (so every approach mismatches), moved by the frame's mean brightness so
    each frame's probabilities differ."""

    def predict(self, images, actions):
        out = np.zeros((len(images), len(actions), 3), np.float32)
        for i, im in enumerate(images):
            d = float(np.asarray(im).mean()) / 255 * 0.3
            out[i, :] = (0.05, 0.9 - d, 0.05 + d)
        return out


@pytest.fixture(scope="module")
def folder_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("rec_review")
    data = root / "mine"
    import_dataset("folder", make_folder(root / "src"), data, size=64, video="png")
    return data


def test_review_recording_per_episode_holds_frames_probabilities_phases_and_verdicts(folder_data, tmp_path):
    ds = Dataset(folder_data)
    review = review_dataset(ds, Shade(), camera="front", progress=False, rerun=tmp_path / "review.rrd")
    files = write_review(review, tmp_path / "out", timelines=False)
    listed = {
        e["episode"]: e["recording"] for e in json.loads((tmp_path / "out" / "review.json").read_text())["episodes"]
    }
    assert files["json"] and listed == {e: str(tmp_path / f"review-{e}.rrd") for e in ds.episode_ids}
    for ep in review.episodes:
        rows = read_rrd(ep.recording)
        frames = list(ds.iter_frames(ep.episode, "front"))
        assert (
            [f for f, _ in rows["/camera"] if f is not None] == list(range(ep.num_frames)) == list(range(len(frames)))
        )
        # the model's answer on each checked frame, at that frame (FrameEvents round to 4 decimals)
        want = Shade().predict(frames, review.actions)
        checked = sorted({f for s in ep.segments for ph in (s.pre, s.post) for f in range(*ph)})
        for j, a in enumerate(review.actions):
            got = scalars(rows, "/" + entity("probs", a, "effect"))
            assert got == {f: pytest.approx(float(want[f, j, 1]), abs=1e-4) for f in checked}
        # each segment's phases start where the dataset says; its alarm and verdict are logged
        phases = texts(rows, "/events/phase")
        for s in ep.segments:
            for name in ("pre", "core", "post"):
                start, end = getattr(s, name)
                if end > start:
                    assert (start, f"{s.action}: {name} (segment {s.index})") in phases
        alarms = texts(rows, "/events/anomaly")
        assert [f for f, _ in alarms] == [s.alarm_frame for s in ep.segments]
        assert all(t.startswith(f"precondition violated: {s.action}") for (_, t), s in zip(alarms, ep.segments))
        verdicts = [t for _, t in texts(rows, "/events/segment")]
        assert [t.split(";")[0] for t in verdicts] == [
            f"segment {s.index} {s.action}: {s.verdict}" for s in ep.segments
        ]


def test_cli_rerun_option_rejects_a_non_rrd_name_and_names_the_install_when_rerun_is_missing(
    folder_data, tmp_path, capsys, monkeypatch
):
    review = ["review", "--run", str(tmp_path / "no_run"), "--data", str(folder_data), "--out", str(tmp_path / "o")]
    assert main([*review, "--rerun", str(tmp_path / "r.txt")]) == 2
    assert "ending in .rrd" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "rerun", None)  # `import rerun` now raises ImportError
    assert main([*review, "--rerun", str(tmp_path / "r.rrd")]) == 2
    assert "pip install 'conditionnet[rerun]'" in capsys.readouterr().err
    assert main(["monitor", "--oracle", "--out", str(tmp_path / "m"), "--rerun", str(tmp_path / "m.rrd")]) == 2
    assert "pip install 'conditionnet[rerun]'" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.rrd"))


def test_cli_monitor_on_the_simulator_records_its_camera(tmp_path, capsys):
    pytest.importorskip("pybullet")
    from PIL import Image

    rrd = tmp_path / "removed.rrd"
    args = ["monitor", "--oracle", "--scenario", "bottle_removed", "--max-ticks", "40", "--image-size", "64"]
    # 40 ticks see the removal, the anomaly and the halt; the run then times out, so the scenario fails (1)
    assert main([*args, "--no-video", "--out", str(tmp_path / "out"), "--rerun", str(rrd)]) == 1
    assert f"rerun recordings (open with `rerun FILE.rrd`): {rrd}" in capsys.readouterr().out
    rows = read_rrd(rrd)
    camera = [r for f, r in rows["/camera"] if f is not None]
    assert len(camera) == 40  # --no-video renders nothing for the oracle; the recording still gets every frame
    pixels = np.asarray(Image.open(io.BytesIO(bytes(camera[-1]["EncodedImage:blob"][0]))))
    assert pixels.shape == (64, 64, 3) and pixels.std() > 5  # a rendered scene, not a blank frame
    (decision,) = [t for _, t in texts(rows, "/events/anomaly")]
    assert decision.startswith("precondition violated: pick up bottle") and "-> halt pick up bottle" in decision
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["files"]["rerun"] == str(rrd)
