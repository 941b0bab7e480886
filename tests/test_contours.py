import copy
import json
import logging
import math

import pytest
import torch

from liptorch.geometry.contours import contours_from_dict, load_contours, save_contours
from liptorch.geometry.polyline import resample_polyline
from liptorch.errors import ContourError, LiptorchError


def test_load_roundtrip(tmp_path, contours_doc):
    p = tmp_path / "c.json"
    p.write_text(json.dumps(contours_doc))
    c = load_contours(p)
    save_contours(c, tmp_path / "d.json")
    c2 = load_contours(tmp_path / "d.json")
    torch.testing.assert_close(c.outer_upper, c2.outer_upper)


def test_units_cm_become_mm(contours_doc):
    doc = copy.deepcopy(contours_doc)
    doc["units"] = "cm"
    for k in ("outer_upper", "outer_lower", "inner_upper", "inner_lower"):
        doc[k] = [[v / 10 for v in p] for p in doc[k]]
    c = contours_from_dict(doc)
    ref = contours_from_dict(contours_doc)
    torch.testing.assert_close(c.outer_upper, ref.outer_upper)


def test_reversed_polylines_are_reversed_back(contours_doc, caplog):
    doc = copy.deepcopy(contours_doc)
    doc["outer_lower"] = doc["outer_lower"][::-1]
    doc["inner_upper"] = doc["inner_upper"][::-1]
    with caplog.at_level(logging.INFO, logger="liptorch.geometry.contours"):
        c = contours_from_dict(doc)
    ref = contours_from_dict(contours_doc)
    torch.testing.assert_close(c.outer_lower, ref.outer_lower)
    torch.testing.assert_close(c.inner_upper, ref.inner_upper)
    assert "reversed" in caplog.text


def _mut(doc, fn):
    doc = copy.deepcopy(doc)
    fn(doc)
    return doc


BAD = {
    "missing key": (lambda d: d.pop("inner_lower"), "inner_lower"),
    "nan": (lambda d: d["outer_upper"][3].__setitem__(0, float("nan")), "outer_upper"),
    "inf": (lambda d: d["inner_upper"][3].__setitem__(1, float("inf")), "inner_upper"),
    "too few": (lambda d: d.__setitem__("inner_upper", d["inner_upper"][:2]), "at least 3"),
    "corners": (lambda d: d["outer_lower"][0].__setitem__(1, d["outer_lower"][0][1] - 2.0), "corner"),
    "crossing": (lambda d: d.__setitem__("outer_upper", [[x, -abs(y) * 3 - 0.1 * (0 < i < 40), z]
                                                          for i, (x, y, z) in enumerate(d["outer_upper"])]), "crossing"),
    "inner outside": (lambda d: d["inner_upper"][20].__setitem__(1, 25.0), "outside"),
    "zero axis": (lambda d: d["axis"].__setitem__("direction", [0, 0, 0]), "axis.direction"),
    "too wide": (lambda d: d.__setitem__("units", "cm"), "mouth width"),
    "too narrow": (lambda d: d.__setitem__("units", "m") or None, "mouth width"),
    "format": (lambda d: d.__setitem__("format", "liptorch-contours/9"), "format"),
    "units": (lambda d: d.__setitem__("units", "inch"), "units"),
    "shape": (lambda d: d.__setitem__("outer_upper", [[1, 2]] * 5), "outer_upper"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_contours_one_line_error(contours_doc, case):
    fn, needle = BAD[case]
    doc = _mut(contours_doc, fn)
    if case == "too narrow":  # 50 mm read as metres is far too wide; scale down instead
        doc = _mut(contours_doc, lambda d: [d.__setitem__(k, [[v / 10 for v in p] for p in d[k]])
                                             for k in ("outer_upper", "outer_lower", "inner_upper", "inner_lower")])
    with pytest.raises(ContourError) as ei:
        contours_from_dict(doc)
    msg = str(ei.value)
    assert isinstance(ei.value, LiptorchError)
    assert "\n" not in msg and needle in msg, msg


def test_bad_json_file(tmp_path):
    p = tmp_path / "x.json"
    p.write_text("{not json")
    with pytest.raises(ContourError, match="JSON"):
        load_contours(p)
    with pytest.raises(ContourError, match="not found"):
        load_contours(tmp_path / "missing.json")


def test_resample_arc_length_uniform_and_batched():
    th = torch.linspace(0, math.pi, 50, dtype=torch.float64) ** 2 / math.pi
    p = torch.stack([torch.cos(th), torch.sin(th), torch.zeros_like(th)], -1)
    r = resample_polyline(p, 33)
    seg = (r[1:] - r[:-1]).norm(dim=-1)
    assert (seg.max() - seg.min()) / seg.mean() < 0.02
    torch.testing.assert_close(r[0], p[0])
    torch.testing.assert_close(r[-1], p[-1])
    batch = torch.stack([p, p * 2])
    torch.testing.assert_close(resample_polyline(batch, 33)[1], resample_polyline(p * 2, 33))
