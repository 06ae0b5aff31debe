"""Held-out looks (`SceneConfig.looks`): they change how an episode looks, never what happens in it."""

import numpy as np
import pytest

from conditionnet.sim.config import Looks, Randomization, Scenario, SceneConfig
from conditionnet.sim.layout import PALETTE, draw_episode


def _draw(looks: Looks, seed: int = 4):
    return draw_episode(SceneConfig(looks=looks), Randomization(), Scenario(), np.random.default_rng(seed))


def test_default_looks_draw_exactly_the_training_episode():
    a, b = _draw(Looks()), draw_episode(SceneConfig(), Randomization(), Scenario(), np.random.default_rng(4))
    assert a.layout == b.layout and a.colours == b.colours and a.noise_seed == b.noise_seed
    assert a.distractors == [] and [c.eye for c in a.cameras.values()] == [c.eye for c in b.cameras.values()]


def test_looks_change_appearance_but_not_layout_dirt_or_the_episode_noise():
    base = _draw(Looks())
    moved = _draw(Looks(camera_offset=0.1, palette="novel", distractors=3))
    assert moved.layout == base.layout and moved.dirt_spots == base.dirt_spots and moved.noise_seed == base.noise_seed
    for name in ("front", "side"):
        shift = np.linalg.norm(np.subtract(moved.cameras[name].eye, base.cameras[name].eye))
        assert shift == pytest.approx(0.1)
    for name in ("bottle", "cup", "cloth", "table"):
        assert np.linalg.norm(np.subtract(moved.colours[name], PALETTE[name])) >= 0.35 + Randomization().colour
    assert moved.colours["juice"] == base.colours["juice"]  # the liquid and the dirt keep their meaning
    assert len(moved.distractors) == 3 and len({d.xy for d in moved.distractors}) == 3
    assert _draw(Looks(distractors=3)).distractors == _draw(Looks(distractors=3)).distractors  # deterministic


def test_random_palette_spans_colours_keeps_labels_visible_and_the_layout():
    base = _draw(Looks())
    draws = [_draw(Looks(palette="random"), seed) for seed in range(40)]
    assert draws[4].layout == base.layout and draws[4].noise_seed == base.noise_seed
    for name in ("bottle", "cup", "cloth", "table"):
        rgb = np.array([d.colours[name] for d in draws])
        assert rgb.std(axis=0).min() > 0.15  # far wider than the training jitter (uniform +-0.12: std 0.07)
        for label in ("juice", "dirt"):  # a table or cup of the juice's or the dirt's colour would hide them
            assert np.linalg.norm(rgb - np.asarray(PALETTE[label]), axis=1).min() >= 0.35
        if name != "table":  # each object stands out from the table it lies on
            table = np.array([d.colours["table"] for d in draws])
            assert np.linalg.norm(rgb - table, axis=1).min() >= 0.35
    assert all(d.colours["juice"] == _draw(Looks(), seed).colours["juice"] for seed, d in enumerate(draws[:5]))
    assert _draw(Looks(palette="random")).colours == _draw(Looks(palette="random")).colours  # deterministic


def test_a_palette_share_mixes_palette_and_training_episodes_without_moving_either():
    seeds = range(60)
    plain = [_draw(Looks(), seed) for seed in seeds]
    full = [_draw(Looks(palette="random"), seed) for seed in seeds]
    mixed = [_draw(Looks(palette="random", palette_share=0.3), seed) for seed in seeds]
    taken = [m.colours == f.colours for m, f in zip(mixed, full, strict=True)]
    kept = [m.colours == p.colours for m, p in zip(mixed, plain, strict=True)]
    assert all(t != k for t, k in zip(taken, kept, strict=True))  # each episode one palette or the other, whole
    assert 0.15 <= np.mean(taken) <= 0.45  # about the share asked for
    assert all(m.layout == p.layout and m.noise_seed == p.noise_seed for m, p in zip(mixed, plain, strict=True))
    again = [_draw(Looks(palette="random", palette_share=0.3), seed).colours for seed in seeds]
    assert again == [m.colours for m in mixed]  # deterministic


def test_random_palette_recolours_the_tabletop_suite_too():
    from conditionnet.sim.tabletop import TabletopScenario
    from conditionnet.sim.tabletop.layout import PALETTE as TT_PALETTE
    from conditionnet.sim.tabletop.layout import RECOLOUR
    from conditionnet.sim.tabletop.layout import draw_episode as tt_draw

    def draw(looks):
        return tt_draw(SceneConfig(looks=looks), Randomization(), TabletopScenario(), np.random.default_rng(3))

    plain, random = draw(Looks()), draw(Looks(palette="random"))
    assert any(random.colours[n] != plain.colours[n] for n in RECOLOUR)
    assert all(random.colours[n] == plain.colours[n] for n in TT_PALETTE if n not in RECOLOUR)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"camera_offset": 1.0}, "camera_offset"),
        ({"palette": "neon"}, "palette"),
        ({"light": 5}, "light"),
        ({"distractors": 9}, "distractors"),
        ({"palette": "random", "palette_share": 0.0}, "palette_share"),
        ({"palette_share": 0.5}, "palette_share"),
    ],
)
def test_bad_looks_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=f"Looks.{field}"):
        Looks(**kwargs)


def test_a_dim_scene_with_distractors_renders_differently():
    from conditionnet.sim import BartendingScene

    with BartendingScene(SceneConfig(cameras=("front",), image_size=(64, 64)), seed=2) as scene:
        plain = scene.render()["front"]
    looks = Looks(light=0.6, distractors=6)
    with BartendingScene(SceneConfig(cameras=("front",), image_size=(64, 64), looks=looks), seed=2) as scene:
        dim = scene.render()["front"]
    assert dim.mean() < plain.mean() - 5  # less light


def test_sim_generate_takes_the_looks_and_records_them(tmp_path, capsys):
    import json

    from conditionnet.cli import main

    assert main(["sim", "generate", "--episodes", "1", "--light", "5", "--out", str(tmp_path / "bad")]) == 2
    assert "Looks.light" in capsys.readouterr().err and not (tmp_path / "bad").exists()
    argv = ["sim", "generate", "--episodes", "1", "--workers", "1", "--palette", "novel", "--distractors", "2"]
    assert main([*argv, "--cameras", "front", "--image-size", "64", "--out", str(tmp_path / "d"), "--no-preview"]) == 0
    scene = json.loads((tmp_path / "d" / "dataset.json").read_text())["extra"]["scene"]
    looks = {"camera_offset": 0.0, "palette": "novel", "palette_share": 1.0, "light": 1.0, "distractors": 2}
    assert scene["looks"] == looks
