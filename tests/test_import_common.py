"""The shared pieces of the importers: the resize rule, the segments CSV, frame-rate sampling."""

import numpy as np
import pytest

from conditionnet.importers import ImportInputError, fit_to_encoder, read_segments_csv
from conditionnet.importers.plans import thirds
from conditionnet.importers.timing import sample_indices


def test_resize_rule_scales_shorter_side_and_crops_the_centre():
    img = np.zeros((48, 96, 3), np.uint8)
    img[:, :24] = (255, 0, 0)  # left quarter: outside the centre square, must be cut
    img[:, 24:72] = (0, 200, 0)
    out = fit_to_encoder(img)
    assert out.shape == (224, 224, 3) and out.dtype == np.uint8
    assert out[:, 3:, 0].max() < 20  # no red left (bilinear blends only the first columns)
    assert np.abs(out[:, 3:-3, 1].astype(int) - 200).max() <= 2  # the centre square is what is kept


def test_resize_rule_handles_grey_rgba_16bit_and_portrait():
    assert fit_to_encoder(np.full((10, 7), 9, np.uint8), 28).shape == (28, 28, 3)
    assert fit_to_encoder(np.zeros((30, 20, 4), np.uint8), 28).shape == (28, 28, 3)
    grey16 = np.full((40, 40), 65535, np.uint16)
    assert fit_to_encoder(grey16, 28).min() == 255
    with pytest.raises(ValueError):
        fit_to_encoder(np.zeros((5, 5, 2), np.uint8))


def test_thirds_is_fino_nets_split():
    assert thirds(0, 9) == ((0, 3), (3, 6), (6, 9))
    assert thirds(10, 14) == ((10, 11), (11, 13), (13, 14))
    assert thirds(0, 2) is None


def test_sample_indices_subsamples_by_time():
    ts = [i / 30 for i in range(30)]
    assert sample_indices(ts, 10) == list(range(0, 30, 3))
    jitter = [0.0, 0.09, 0.21, 0.3, 0.41]
    assert sample_indices(jitter, 10) == [0, 1, 2, 3, 4]


def _csv(tmp_path, text):
    p = tmp_path / "seg.csv"
    p.write_text(text)
    return p


def test_segments_csv_parses_rows_with_line_numbers(tmp_path):
    rows = read_segments_csv(
        _csv(
            tmp_path,
            (
                "episode,action,pre_start,pre_end,core_start,core_end,post_start,post_end,success,failure\n"
                "# a comment\n"
                "e1,Pick  up bottle,0,2,2,4,4,6,yes,\n"
                "\n"
                "e1,pour juice into cup,,,,,,,0,spill\n"
            ),
        )
    )
    assert [r.line for r in rows] == [3, 5]
    assert rows[0].action == "Pick up bottle" and rows[0].ranges == ((0, 2), (2, 4), (4, 6)) and rows[0].success
    assert rows[1].ranges is None and rows[1].success is False and rows[1].failure == "spill"


@pytest.mark.parametrize(
    "text, line, words",
    [
        ("episode,acton\ne1,x\n", 1, "unknown column"),
        ("action\nx\n", 1, "no 'episode' column"),
        ("episode,success\ne1,2\n", 2, "outside its range"),
        ("episode,pre_start,pre_end\ne1,0,1\n", 1, "all six"),
        ("episode,pre_start,pre_end,core_start,core_end,post_start,post_end\ne1,0,3,2,4,4,6\n", 2, "overlap"),
        ("episode,pre_start,pre_end,core_start,core_end,post_start,post_end\ne1,3,3,3,4,4,6\n", 2, "empty or reversed"),
        ("episode,pre_start,pre_end,core_start,core_end,post_start,post_end\ne1,0,x,2,4,4,6\n", 2, "not a frame index"),
        ("episode,pre_start,pre_end,core_start,core_end,post_start,post_end\ne1,0,1,,,,\n", 2, "only"),
        ("episode,failure\ne1,Bad Kind\n", 2, "not a failure kind"),
        ("episode,action\ne1,a,b\n", 2, "cells"),
    ],
)
def test_segments_csv_errors_name_file_line_and_fix(tmp_path, text, line, words):
    path = _csv(tmp_path, text)
    with pytest.raises(ImportInputError) as err:
        read_segments_csv(path)
    assert err.value.line == line and err.value.file == str(path)
    assert words in str(err.value) and "fix:" in str(err.value) and f"seg.csv:{line}" in str(err.value)
