"""Feature shards keyed by video content: relabelling reuses tokens, re-rendering re-encodes one camera,
shared caches, concurrent writers, the old layout, the other-dtype fallback, `--check` and the validator."""

from __future__ import annotations

import json
import logging
import shutil
import threading

import numpy as np
import pytest
import torch

from conditionnet.datasets import Dataset
from conditionnet.datasets.synthetic import make_synthetic_dataset
from conditionnet.encoders import ImageEncoder, VisionTransformer, ViTConfig
from conditionnet.features import FeatureCache, FeaturesMissingError, check_cache, sibling_dtype_key
from conditionnet.features import store as store_mod
from conditionnet.features.store import CacheDir, cache_dir_for, read_shard_header


def _tiny_encoder(dtype="fp32", seed=0) -> ImageEncoder:
    torch.manual_seed(seed)
    cfg = ViTConfig(name="tiny", dim=32, depth=1, num_heads=2, pos_grid=4, image_size=28)
    return ImageEncoder(VisionTransformer(cfg), source="test", dtype=dtype)


@pytest.fixture(scope="module")
def enc():
    return _tiny_encoder()


@pytest.fixture()
def data(tmp_path):
    # 3 episodes x 2 cameras x 16 frames: pre [0, 6), core [6, 10), post [10, 16); 12 labelled frames
    return make_synthetic_dataset(tmp_path / "ds", episodes=3, image_size=32, video="png")


def _edit_segment(data, eid, **changes):
    path = data / "episodes" / eid / "episode.json"
    meta = json.loads(path.read_text())
    meta["segments"][0].update(changes)
    path.write_text(json.dumps(meta))


def _rerender(data, eid, camera, video):
    """Replace one camera's frames with different pixels (same count, size and format)."""
    other = make_synthetic_dataset(
        data.parent / f"other-{video}", episodes=3, image_size=32, video=video, seed=7, split=False
    )
    target = data / "episodes" / eid / (camera if video == "png" else f"{camera}.mp4")
    if video == "png":
        shutil.rmtree(target)
        shutil.copytree(other / "episodes" / "ep0000" / camera, target)
    else:
        shutil.copyfile(other / "episodes" / "ep0000" / f"{camera}.mp4", target)


def _build(data, enc, **kw):
    return FeatureCache.build(data, enc, progress=False, **kw).build_stats


def test_relabelling_reuses_every_frame(data, enc):
    first = FeatureCache.build(data, enc, progress=False)
    before = {k: first.tokens(*k) for k in [("ep0000", "front", 3), ("ep0002", "side", 12)]}
    _edit_segment(data, "ep0000", action="grab the bottle")  # text
    ok = not Dataset(data).meta("ep0001").segments[0].success
    _edit_segment(data, "ep0001", success=ok, precondition_met=True, failure="none" if ok else "drop")  # success
    _edit_segment(data, "ep0002", pre=[0, 4], core=[4, 10])  # boundary: frames 4, 5 lose their label
    s = _build(data, enc)
    assert s.frames_encoded == 0 and s.shards_written == 0 and s.shards_skipped == 6
    assert s.frames_reused == 72 - 4 and s.frames_dropped == 4 and s.shards_removed == 0
    cache = FeatureCache.open(data, enc)
    for k, t in before.items():
        assert torch.equal(cache.tokens(*k), t)
    assert not cache.has("ep0002", "front", 4)  # dropped: no dataset needs it any more


def test_extended_boundary_encodes_only_the_new_frames(data, enc):
    _build(data, enc)
    _edit_segment(data, "ep0001", core=[6, 8], post=[8, 16])  # frames 8, 9 become labelled
    with pytest.raises(FeaturesMissingError, match="4 frames of 1 episodes missing"):
        FeatureCache.open(data, enc)
    s = _build(data, enc)
    assert s.frames_encoded == 2 * 2 and s.frames_reused == 72 and s.shards_written == 2
    cache = FeatureCache.open(data, enc)
    frame = Dataset(data).read_frames("ep0001", "side", [8])[0]
    assert torch.allclose(cache.tokens("ep0001", "side", 8).float(), enc.encode(frame[None])[0], atol=2e-3)
    assert cache.frames("ep0001", "side") == list(range(6)) + list(range(8, 16))


@pytest.mark.parametrize("video", ["png", "mp4"])
def test_rerendered_video_re_encodes_that_camera(tmp_path, enc, video, caplog):
    data = make_synthetic_dataset(tmp_path / "ds", episodes=3, image_size=32, video=video)
    first = FeatureCache.build(data, enc, progress=False)
    old_id = first._entries[("ep0001", "front")].video
    _rerender(data, "ep0001", "front", video)
    with pytest.raises(FeaturesMissingError, match="stale"):
        FeatureCache.open(data, enc)
    with caplog.at_level(logging.INFO, logger="conditionnet.features.cache"):
        s = _build(data, enc)
    assert s.frames_encoded == 12 and s.shards_written == 1 and s.shards_skipped == 5
    assert s.videos_changed == ["ep0001/front"]
    assert any("ep0001 camera front: video changed" in r.getMessage() for r in caplog.records)
    assert s.shards_removed == 1 and not CacheDir(first.root, enc.cache_key).shard_path(old_id).exists()
    cache = FeatureCache.open(data, enc)
    frame = Dataset(data).read_frames("ep0001", "front", [2])[0]
    assert torch.allclose(cache.tokens("ep0001", "front", 2).float(), enc.encode(frame[None])[0], atol=2e-3)


def test_video_hashes_are_cached_by_size_and_mtime(data, enc, monkeypatch):
    calls = []
    real = store_mod.hash_video
    monkeypatch.setattr(store_mod, "hash_video", lambda p: calls.append(p) or real(p))
    _build(data, enc)
    assert len(calls) == 6
    calls.clear()
    FeatureCache.open(data, enc)
    assert calls == []  # a stat per video, no hashing
    png = next((data / "episodes" / "ep0000" / "side").glob("*.png"))
    png.touch()  # same pixels, newer mtime: hashed again, same id, nothing to encode
    assert len(FeatureCache.open(data, enc)) == 72 and len(calls) == 1


def test_all_frames_keeps_unlabelled_frames(data, enc):
    assert _build(data, enc, all_frames=True).frames_encoded == 96
    _edit_segment(data, "ep0000", pre=[0, 4], core=[4, 10])
    assert _build(data, enc, all_frames=True).frames_dropped == 0
    FeatureCache.open(data, enc, require="all")
    s = _build(data, enc)  # labelled frames only from now on: core frames go
    assert s.frames_encoded == 0 and s.frames_dropped == 3 * 2 * 4 + 2 * 2


def test_shared_cache_two_datasets(tmp_path, data, enc):
    copy = tmp_path / "copy"
    shutil.copytree(data, copy, ignore=shutil.ignore_patterns("features"))
    _build(data, enc)
    (copy / "features").symlink_to(data / "features")
    s = _build(copy, enc)  # same videos, other paths: hashed once, nothing encoded
    assert s.frames_encoded == 0 and s.frames_reused == 72 and s.videos_hashed == 6

    _edit_segment(copy, "ep0000", core=[6, 8], post=[8, 16])  # the copy needs frames 8, 9 ...
    _edit_segment(copy, "ep0001", pre=[0, 3], core=[3, 10])  # ... and no longer 3, 4, 5
    s = _build(copy, enc)
    assert s.frames_encoded == 4 and s.frames_dropped == 0  # the original still needs 3, 4, 5
    FeatureCache.open(data, enc)
    FeatureCache.open(copy, enc)

    _edit_segment(data, "ep0001", pre=[0, 3], core=[3, 10])
    s = _build(data, enc)
    assert s.frames_encoded == 0 and s.frames_dropped == 3 * 2  # now neither needs 3, 4, 5
    assert FeatureCache.open(copy, enc).frames("ep0000", "front") == list(range(6)) + list(range(8, 16))
    assert check_cache(copy, enc.cache_key).complete and check_cache(data, enc.cache_key).complete

    shutil.rmtree(copy)
    s = _build(data, enc)  # the copy is gone: its frames 8, 9 go too
    assert s.frames_dropped == 2 * 2 and len(FeatureCache.open(data, enc)) == 72 - 6


def test_copied_cache_is_independent(tmp_path, data, enc):
    _build(data, enc)
    copy = tmp_path / "copy"
    shutil.copytree(data, copy)  # features/ copied with it (it names the original as a user)
    _edit_segment(copy, "ep0000", pre=[0, 2], core=[2, 10])
    s = _build(copy, enc)
    assert s.frames_encoded == 0 and s.frames_dropped == 4 * 2  # the original does not use this copy
    root = cache_dir_for(data, enc.cache_key)
    assert len(FeatureCache.open(data, enc)) == 72 and len(list((root / "datasets").glob("*.json"))) == 1


def test_concurrent_writers_merge_without_loss(tmp_path):
    root = tmp_path / "cache"
    errors = []

    def writer(offset):
        store = CacheDir(root, "k")  # each writer its own instance (and lock descriptor), like a process
        try:
            for i in range(25):
                f = offset + 2 * i
                store.merge("v", np.array([f]), np.full((1, 3, 4), f, np.float16))
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=writer, args=(o,)) for o in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    path = CacheDir(root, "k").shard_path("v")
    meta, frames, tokens = store_mod.read_shard(path)
    assert frames.tolist() == list(range(50)) and meta["video"] == "v"
    assert np.array_equal(tokens[:, 0, 0], np.arange(50, dtype=np.float16))
    mtime = path.stat().st_mtime_ns
    CacheDir(root, "k").merge("v", np.array([3]), np.zeros((1, 3, 4), np.float16))  # already there
    assert path.stat().st_mtime_ns == mtime and store_mod.read_shard(path)[2][3, 0, 0] == 3


def _write_v1_cache(data, enc):
    """A cache as the format-1 code wrote it: shards keyed by episode and camera, fingerprinted."""
    from safetensors.torch import save_file

    from conditionnet.features.store import FORMAT_NAME, labelled_frames, v1_fingerprint

    ds = Dataset(data)
    root = cache_dir_for(data, enc.cache_key)
    (root / "shards").mkdir(parents=True)
    for eid in ds.episode_ids:
        frames = labelled_frames(ds.meta(eid))
        for cam in ("front", "side"):
            tokens = enc.encode(ds.read_frames(eid, cam, frames)).half()
            meta = {
                "format": FORMAT_NAME,
                "cache_key": enc.cache_key,
                "episode_id": eid,
                "camera": cam,
                "fingerprint": v1_fingerprint(ds, eid, cam),
            }
            save_file(
                {"frames": torch.tensor(frames), "tokens": tokens},
                str(root / "shards" / f"{eid}__{cam}.safetensors"),
                metadata=meta,
            )
    (root / "index.json").write_text(
        json.dumps(
            {"format": FORMAT_NAME, "version": 1, "cache_key": enc.cache_key, "encoder": enc.describe(), "entries": []}
        )
    )
    return root


def test_version_1_cache_is_converted_never_misread(data, enc, caplog):
    root = _write_v1_cache(data, enc)
    _edit_segment(data, "ep0002", action="lift the bottle")  # its v1 fingerprint no longer matches
    with pytest.raises(FeaturesMissingError, match="version 1.*convert"):
        FeatureCache.open(data, enc)
    from conditionnet.features.store import cache_problems  # what `conditionnet data validate` adds

    warnings = [p for p in cache_problems(data) if p.field.startswith("features/")]
    assert len(warnings) == 1 and "format version 1" in warnings[0].message and warnings[0].severity == "warning"
    with caplog.at_level(logging.INFO, logger="conditionnet.features.cache"):
        s = _build(data, enc)
    assert s.frames_converted == 48 and s.frames_encoded == 24  # ep0002 is encoded again, not trusted
    assert any("version-1 shards do not match" in r.getMessage() for r in caplog.records)
    assert sorted(p.name for p in (root / "shards").iterdir()) == [
        "ep0002__front.safetensors",
        "ep0002__side.safetensors",
    ]
    cache = FeatureCache.open(data, enc)
    ds = Dataset(data)
    for eid in ("ep0000", "ep0002"):
        frame = ds.read_frames(eid, "side", [11])[0]
        assert torch.allclose(cache.tokens(eid, "side", 11).float(), enc.encode(frame[None])[0], atol=2e-3)
    assert json.loads((root / "index.json").read_text())["version"] == 2


def test_other_dtype_cache_is_served(data, caplog):
    fp32, bf16 = _tiny_encoder("fp32"), _tiny_encoder("bf16")
    assert sibling_dtype_key(fp32.cache_key) == bf16.cache_key and sibling_dtype_key(bf16.cache_key) == fp32.cache_key
    assert sibling_dtype_key("patch-color-d32-g4-s0") is None
    with pytest.raises(FeaturesMissingError, match="no cached features"):
        FeatureCache.open(data, bf16)  # neither exists: the error is about the asked key
    FeatureCache.build(data, fp32, progress=False)
    with caplog.at_level(logging.INFO, logger="conditionnet.features.cache"):
        served = FeatureCache.open(data, bf16)
    assert served.cache_key == fp32.cache_key and len(served) == 72
    lines = [r.getMessage() for r in caplog.records if r.name == "conditionnet.features.cache"]
    assert len(lines) == 1 and bf16.cache_key in lines[0] and fp32.cache_key in lines[0]
    with pytest.raises(FeaturesMissingError, match="no cached features"):
        FeatureCache.open(data, bf16, accept_other_dtype=False)

    FeatureCache.build(data, bf16, progress=False, episode_ids=["ep0000"])  # bf16 incomplete: still fp32
    assert FeatureCache.open(data, bf16).cache_key == fp32.cache_key
    with pytest.raises(FeaturesMissingError, match="incomplete"):
        FeatureCache.open(data, bf16, accept_other_dtype=False)
    FeatureCache.build(data, bf16, progress=False)
    assert FeatureCache.open(data, bf16).cache_key == bf16.cache_key

    _edit_segment(data, "ep0001", core=[6, 8], post=[8, 16])  # both incomplete: the asked key's error
    with pytest.raises(FeaturesMissingError, match="incomplete") as err:
        FeatureCache.open(data, fp32)
    assert "--dtype fp32" in str(err.value)


def test_cli_check_reports_cached_stale_missing(data, monkeypatch, capsys):
    from conditionnet.cli import main

    monkeypatch.setattr("conditionnet.encoders.load_image_encoder", lambda **kw: _tiny_encoder())
    enc = _tiny_encoder()
    _build(data, enc)
    _edit_segment(data, "ep0000", core=[6, 8], post=[8, 16])  # 2 new frames x 2 cameras missing
    _rerender(data, "ep0001", "front", "png")  # 12 stale
    root = cache_dir_for(data, enc.cache_key)
    shards = sorted((root / "videos").iterdir())

    assert main(["features", str(data), "--check"]) == 1
    out = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: line.split()[1:6] for line in out if line.startswith("ep0")}
    #                 cameras needed cached stale missing
    assert rows == {
        "ep0000": ["2", "28", "24", "0", "4"],
        "ep0001": ["2", "24", "12", "12", "0"],
        "ep0002": ["2", "24", "24", "0", "0"],
    }
    total = [line for line in out if line.startswith("total:")][0]
    assert "3 episodes (2 incomplete)" in total and "60 cached, 12 stale" in total and "4 missing" in total
    assert sorted((root / "videos").iterdir()) == shards  # nothing encoded

    assert main(["features", str(data), "--no-progress"]) == 0
    assert "encoded 16 frames" in capsys.readouterr().out
    assert main(["features", str(data), "--check"]) == 0
    assert "76 cached, 0 stale" in capsys.readouterr().out


def test_validate_warns_about_a_stale_cache(data, enc):
    from conditionnet.features.store import cache_problems  # what `conditionnet data validate` adds

    _build(data, enc)
    assert not [p for p in cache_problems(data) if p.field.startswith("features/")]
    _edit_segment(data, "ep0002", core=[6, 9], post=[9, 16])
    problems = cache_problems(data)
    (warning,) = [p for p in problems if p.field.startswith("features/")]
    assert warning.severity == "warning"
    assert "lacks 2 of 74 labelled frames" in warning.message and "ep0002" in warning.message
    assert "conditionnet features" in warning.fix and "--dtype fp32" in warning.fix
    assert not [p for p in problems if p.severity == "error"]
    from conditionnet.cli import main

    assert main(["data", "validate", "--no-frames", str(data)]) == 0  # a warning, not an error


def test_reader_follows_a_shard_rewritten_after_open(data, enc):
    _build(data, enc)
    cache = FeatureCache.open(data, enc)  # rows known, shard not opened yet
    expected = cache.frames("ep0001", "front")
    _edit_segment(data, "ep0001", core=[6, 8], post=[8, 16])
    _build(data, enc)  # the shard now holds frames 8, 9 too: row numbers after 7 moved
    frame = Dataset(data).read_frames("ep0001", "front", [12])[0]
    assert torch.allclose(cache.tokens("ep0001", "front", 12).float(), enc.encode(frame[None])[0], atol=2e-3)
    assert cache.frames("ep0001", "front") == sorted(set(expected) | {8, 9})
    assert read_shard_header(cache.root / cache._entries[("ep0001", "front")].file)[1].tolist()[6:8] == [8, 9]
