"""`--executor ray`: generation and feature caching as Ray tasks give the same files as the process pool.

One local Ray with 2 CPUs on loopback serves the module (starting it takes a few seconds).
"""

import hashlib
import json
import shutil
import sys
import time
from pathlib import Path

import pytest

from conditionnet.cli import main
from conditionnet.datasets.executors import RayUnavailableError, import_ray, ray_session
from conditionnet.datasets.synthetic import make_synthetic_dataset
from conditionnet.features import FeatureCache
from conditionnet.features.cache import Executor
from conditionnet.sim.config import SceneConfig
from conditionnet.sim.generate import GenerateConfig, generate
from conditionnet.testing import PatchColorEncoder


def digests(root: Path, skip=()) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not any(part in skip for part in p.relative_to(root).parts)
    }


@pytest.fixture(scope="module")
def ray():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    yield ray
    ray.shutdown()


def _sim_config(out: Path, executor: str) -> GenerateConfig:
    scene = SceneConfig(image_size=(32, 32), cameras=("front",), renderer="tiny")
    return GenerateConfig(out=out, episodes=3, workers=2, scene=scene, progress=False, executor=executor)


def test_generate_on_ray_writes_the_pools_bytes_and_resumes(tmp_path, ray):
    pool = generate(_sim_config(tmp_path / "pool", "pool"))
    on_ray = generate(_sim_config(tmp_path / "ray", "ray"))
    assert (pool.written, on_ray.written, on_ray.errors) == (3, 3, [])
    a, b = digests(tmp_path / "pool"), digests(tmp_path / "ray")
    assert len([k for k in a if k.endswith(".mp4")]) == 3
    assert a == b  # episodes, videos, dataset.json, split.json and the contact sheet
    assert ray.is_initialized()  # the Ray this process joined is left running
    again = generate(_sim_config(tmp_path / "ray", "ray"))
    assert (again.written, again.skipped) == (0, 3)
    assert digests(tmp_path / "ray") == b


def test_an_interrupted_ray_run_leaves_no_partial_episode_and_resumes(tmp_path, ray, monkeypatch):
    import conditionnet.sim.generate as gen

    record = gen._record

    def interrupt_after_first(report, bar, kind, eid, payload):
        record(report, bar, kind, eid, payload)
        raise KeyboardInterrupt  # as Ctrl-C in the parent while the other actor is mid-episode

    monkeypatch.setattr(gen, "_record", interrupt_after_first)
    cfg = _sim_config(tmp_path / "d", "ray")
    with pytest.raises(KeyboardInterrupt):
        generate(cfg)
    episodes = tmp_path / "d" / "episodes"
    assert [p.name for p in episodes.iterdir() if p.name.startswith(".tmp-")] == []
    assert 1 <= len(list(episodes.iterdir())) < 3
    monkeypatch.setattr(gen, "_record", record)
    resumed = generate(cfg)
    assert resumed.skipped >= 1 and resumed.written + resumed.skipped == 3 and not resumed.errors


def test_map_on_actors_reports_failures_and_abandoned_items(ray):
    from conditionnet.datasets.executors import map_on_actors

    @ray.remote(num_cpus=1)
    class Square:
        def run(self, x, seconds):
            import time

            time.sleep(seconds)
            if x == 3:
                raise ValueError("three")
            return x * x

    got = dict(map_on_actors(ray, [Square.remote(), Square.remote()], "run", [(i, 0) for i in range(5)]))
    assert {k[0]: v for k, v in got.items() if not isinstance(v, Exception)} == {0: 0, 1: 1, 2: 4, 4: 16}
    assert "three" in str(got[(3, 0)])
    abandoned = []
    actors = [Square.remote(), Square.remote()]
    results = map_on_actors(ray, actors, "run", [(1, 0), (2, 30)], on_abandon=abandoned.append)
    assert next(results) == ((1, 0), 1)
    t0 = time.perf_counter()
    results.close()  # the caller stops early: the 30 s task is killed, not waited for
    assert abandoned == [(2, 30)] and time.perf_counter() - t0 < 10


def cache_contents(features: Path) -> dict[str, object]:
    """Every file of a feature cache by content: shards as (metadata, frames, tokens) digests, because
    safetensors writes its metadata map in a random order (two builds in one process differ in bytes too),
    and the registration record without its `updated` time."""
    out: dict[str, object] = {}
    for p in sorted(features.rglob("*")):
        rel = str(p.relative_to(features))
        if p.suffix == ".safetensors":
            from safetensors import safe_open
            from safetensors.numpy import load_file

            with safe_open(str(p), framework="np") as f:
                meta = f.metadata()
            arrays = load_file(p)
            out[rel] = (meta, {k: hashlib.sha256(v.tobytes()).hexdigest() for k, v in arrays.items()})
        elif p.parent.name == "datasets":
            out[rel] = {k: v for k, v in json.loads(p.read_text()).items() if k != "updated"}
        elif p.is_file() and not p.name.startswith("."):
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def test_features_on_ray_write_the_same_cache_and_resume(tmp_path, ray):
    data = make_synthetic_dataset(tmp_path / "ds", episodes=3, image_size=32)
    enc = PatchColorEncoder()
    FeatureCache.build(data, enc, batch_size=4, progress=False)
    local = cache_contents(data / "features")
    shutil.rmtree(data / "features")
    cache = FeatureCache.build(data, enc, batch_size=4, progress=False, executor=Executor("ray", workers=2))
    assert cache.build_stats.frames_encoded == 3 * 2 * 12 and cache.build_stats.shards_written == 6
    assert cache_contents(data / "features") == local
    assert len([k for k in local if k.endswith(".safetensors")]) == 6
    again = FeatureCache.build(data, enc, progress=False, executor=Executor("ray", workers=2))
    assert again.build_stats.frames_encoded == 0 and again.build_stats.shards_skipped == 6


def test_cli_options_and_their_errors(tmp_path, capsys):
    args = ["sim", "generate", "--episodes", "1", "--out", str(tmp_path / "d"), "--address", "auto"]
    assert main(args) == 2
    assert "--executor ray" in capsys.readouterr().err
    data = make_synthetic_dataset(tmp_path / "ds", episodes=1, image_size=32)
    assert main(["features", str(data), "--address", "auto"]) == 2
    assert "--address needs --executor ray" in capsys.readouterr().err
    assert main(["features", str(data), "--executor", "ray", "--device", "cuda"]) == 2
    assert "encodes on CPU actors" in capsys.readouterr().err


def test_without_ray_the_error_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    with pytest.raises(RayUnavailableError, match=r"pip install 'conditionnet\[ray\]'"):
        import_ray()
    with pytest.raises(RayUnavailableError, match="not installed"):
        with ray_session():
            pass
