"""Tests of the frames-file measures of liptorch.speech.measure (gap over the middle third,
mouth width, aperture, the two vertical overlap measures) and of evaluate_articulation.

The oracles are hand-built lips whose gaps, overlaps and widths are known by construction
(numbers worked out in the comments), never the code under test.  Each tolerance or threshold
is probed by a case on either side of it.
"""
from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from liptorch.errors import ConfigError, FrameInputError
from liptorch.speech.errors import TranscriptError
from liptorch.speech.articulation import (
    ArticulationCriteria, evaluate_articulation, is_rounded_vowel,
)
from liptorch.speech.measure import (
    aperture_mm, lateral_height, middle_gap_mm, mouth_width_mm, overlap_binned_mm,
    overlap_interpolated_mm,
)
from liptorch.speech.transcripts import Phone, Transcript

AXIS = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # lateral = up × front = x


def one_line(exc) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


# --------------------------------------------------------------------------- hand-built lips

def strip_lips(upper_x, upper_rows, lower_x, lower_rows, corner_h=(0.0, 0.0)):
    """Two lips as triangulated strips, like liptorch's section × sample grid.

    ``upper_rows`` / ``lower_rows``: per sample row (outer first, margin last) the heights at
    the sections ``upper_x`` / ``lower_x``.  Two shared corner sections at ``upper_x[0]`` and
    ``upper_x[-1]`` (labelled upper, as in a frames file) with the heights ``corner_h`` (one per
    row), at depths 0 and −1.  The lower strip runs corner, lower sections, corner.
    Returns ``lips (V, 3)``, ``lip (V,)``, ``region (V,)`` (all visible), ``faces (F, 3)``.
    """
    rows = len(upper_rows)
    verts, lip, sections_u, sections_l = [], [], [], []

    def section(x, heights, label):
        idx = []
        for m, h in enumerate(heights):
            idx.append(len(verts))
            verts.append((x, h, -float(m)))
            lip.append(label)
        return idx

    left = section(upper_x[0], corner_h, 0)
    sections_u.append(left)
    for k, x in enumerate(upper_x[1:-1], 1):
        sections_u.append(section(x, [r[k] for r in upper_rows], 0))
    right = section(upper_x[-1], corner_h, 0)
    sections_u.append(right)
    sections_l.append(left)
    for k, x in enumerate(lower_x):
        sections_l.append(section(x, [r[k] for r in lower_rows], 1))
    sections_l.append(right)
    faces = []
    for chain in (sections_u, sections_l):
        for a, b in zip(chain[:-1], chain[1:]):
            for m in range(rows - 1):
                faces += [(a[m], b[m], a[m + 1]), (b[m], b[m + 1], a[m + 1])]
    v = np.array(verts, dtype=np.float64)
    return v, np.array(lip), np.zeros(len(verts), dtype=np.int64), np.array(faces)


def template(gap=4.0, scale=1.0, curve=0.01):
    """A mouth 40·scale mm wide whose margins are parabolas: upper gap/2 + curve·x², lower
    −gap/2 − curve·x² (so the middle-third gap is exactly ``gap``, at x = 0), outer rows 3 mm
    beyond the margins, corners at height 0.  Upper sections every 5 mm, lower every 10 mm."""
    ux = scale * np.linspace(-20, 20, 9)
    lx = scale * np.linspace(-20, 20, 5)[1:-1]
    mu = gap / 2 + curve * (ux / scale) ** 2
    ml = -gap / 2 - curve * (lx / scale) ** 2
    return strip_lips(ux, [mu + 3.0, mu], lx, [ml - 3.0, ml])


def rotated(lips, axis, seed=0):
    """The same lips and axis moved by a rotation and a translation."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    shift = rng.normal(scale=50.0, size=3)
    ax = np.stack([axis[0] @ q.T + shift, axis[1] @ q.T, axis[2] @ q.T])
    return lips @ q.T + shift, ax


# --------------------------------------------------------------------------- gap and width

def test_middle_gap_counts_the_middle_third_only():
    # upper at x = -20..20 (41 points), lower the same; heights flat at +1 / -0.5 except
    # bumps: in the outer thirds (|x| > 6.67) a low upper point and a high lower point, which
    # must not count; the middle third is x in [-6.67, 6.67]
    x = np.arange(-20.0, 21.0)
    up = np.stack([x, 1.0 + 0 * x, 0 * x], 1)
    lo = np.stack([x, -0.5 + 0 * x, 0 * x], 1)
    up[x == -7, 1] = -3.0
    lo[x == 7, 1] = 3.0
    lips = np.concatenate([up, lo])
    lip = np.r_[np.zeros(41, int), np.ones(41, int)]
    assert middle_gap_mm(lips, lip, AXIS) == pytest.approx([1.5])
    # probe the third's edge: x = 6 lies inside it, so a lower point at 0.8 there counts
    lo2 = lo.copy()
    lo2[x == 6, 1] = 0.8
    assert middle_gap_mm(np.concatenate([up, lo2]), lip, AXIS) == pytest.approx([0.2])
    # a crossing (upper below lower) is a negative gap
    up2 = up.copy()
    up2[x == 0, 1] = -1.0
    assert middle_gap_mm(np.concatenate([up2, lo]), lip, AXIS) == pytest.approx([-0.5])


def test_middle_gap_visible_only_ignores_the_inside_of_the_mouth():
    lips, lip, region, _ = template(gap=4.0)
    # an inside vertex of the lower lip at x = 0, 0.1 mm below the upper margin (2.0)
    inside = np.array([[0.0, 1.9, -2.0]])
    lips2 = np.concatenate([lips, inside])
    lip2, region2 = np.r_[lip, 1], np.r_[region, 1]
    assert middle_gap_mm(lips2, lip2, AXIS) == pytest.approx([0.1])
    assert middle_gap_mm(lips2, lip2, AXIS, region2, visible_only=True) == pytest.approx([4.0])


def test_gap_and_width_in_any_axis_frame():
    lips, lip, region, faces = template(gap=2.5, scale=1.1)
    lips[0, 1] = 0.3  # the left corner's first sample at (-22, 0.3); the right one at (22, 0)
    moved, ax = rotated(lips, AXIS, seed=3)
    for L, A in ((lips, AXIS), (moved, ax)):
        assert middle_gap_mm(L, lip, A) == pytest.approx([2.5], abs=1e-9)
        # each corner section holds two vertices of the same lateral coordinate: left
        # (-22, 0.3, 0) = vertex 0 and (-22, 0, -1) = 1, right (22, 0, 0) and (22, 0, -1); the
        # tie rule (the lowest index within 1e-9 mm of the extreme) takes the depth-0 ones,
        # whatever the rotation's last bits
        w = mouth_width_mm(L, lip, A)
        assert w[0] == pytest.approx(np.hypot(44.0, 0.3), abs=1e-9)
        assert aperture_mm(L, lip, faces, A) == pytest.approx([2.5], abs=1e-9)


def test_width_ties_go_to_the_lowest_index():
    """The tie rule itself: vertices within 1e-9 mm of the extreme lateral coordinate tie and
    the lowest index wins; one 1e-6 mm beyond the others wins alone (probe: argmin/argmax in
    place of the rule picks the vertex whose rounding happens to be least)."""
    from liptorch.speech.measure import first_within

    lips, lip, _, _ = template(gap=2.5)
    lips[1, 0] -= 5e-10  # vertex 1 (-20, 0, -1) a hair beyond vertex 0 (-20, 0, 0): still a tie
    lips[0, 1] = 0.3
    assert mouth_width_mm(lips, lip, AXIS) == pytest.approx([np.hypot(40.0, 0.3)], abs=1e-8)
    lips[1, 0] -= 1e-6  # now clearly the extreme: it is the left corner (depth -1)
    expected = np.sqrt((40.0 + 1e-6 + 5e-10) ** 2 + 1.0)
    assert mouth_width_mm(lips, lip, AXIS) == pytest.approx([expected], abs=1e-8)
    vals = np.array([[3.0, 1.0, 1.0 + 1e-12, 2.0], [1.0 + 1e-12, 5.0, 1.0, 1.0]])
    assert first_within(vals, vals.min(axis=1)).tolist() == [1, 0]


def test_width_follows_the_corners():
    for scale in (0.8, 1.0, 1.25):
        lips, lip, _, _ = template(scale=scale)
        assert mouth_width_mm(lips, lip, AXIS) == pytest.approx([40.0 * scale])


# --------------------------------------------------------------------------- overlaps

def test_interpolated_overlap_sees_a_crossing_between_the_sections():
    # lower margin sections at x = -5 (height 0.0) and +5 (height 1.0); the upper margin vertex
    # at x = 0 has height 0.3: the lower surface there is at 0.5 (halfway), so it crosses the
    # upper lip by 0.2 mm, between two lower sections; no lower vertex lies near x = 0
    ux = np.array([-20.0, -10.0, 0.0, 10.0, 20.0])
    lx = np.array([-15.0, -5.0, 5.0, 15.0])
    um = np.array([0.0, 2.0, 0.3, 2.0, 0.0])
    lm = np.array([-2.0, 0.0, 1.0, -2.0])
    lips, lip, region, faces = strip_lips(ux, [um + 3, um], lx, [lm - 3, lm])
    assert overlap_interpolated_mm(lips, lip, faces, AXIS) == pytest.approx([0.2], abs=1e-9)
    # the lower margin vertex at x = 5 (1.0) against the upper surface there (0.3 → 2.0 from
    # x = 0 to 10: 1.15) is 0.15 below it: no crossing from that side
    # the binned measure has no bin holding both lips near x = 0 and sees none (0.25 mm bins
    # starting at x = -20: the upper vertex at 0 and the lower ones at ±5 are apart)
    assert np.isnan(overlap_binned_mm(lips, lip, AXIS)[0])
    # the aperture at the centre (x = 0): upper 0.3, lower surface 0.5
    assert aperture_mm(lips, lip, faces, AXIS) == pytest.approx([-0.2], abs=1e-9)
    moved, ax = rotated(lips, AXIS, seed=5)
    assert overlap_interpolated_mm(moved, lip, faces, ax) == pytest.approx([0.2], abs=1e-9)


def test_interpolated_overlap_from_the_lower_lip_side():
    # now a lower vertex pokes up: lower margin at x = 5 is 1.4, the upper surface there is
    # halfway between 0.3 (x = 0) and 2.0 (x = 10): 1.15 → 0.25 mm; lower at -5 is -1 so
    # the upper vertex at 0 (0.3) is above the lower surface there (0.2)
    ux = np.array([-20.0, -10.0, 0.0, 10.0, 20.0])
    lx = np.array([-15.0, -5.0, 5.0, 15.0])
    um = np.array([0.0, 2.0, 0.3, 2.0, 0.0])
    lm = np.array([-2.0, -1.0, 1.4, -2.0])
    lips, lip, region, faces = strip_lips(ux, [um + 3, um], lx, [lm - 3, lm])
    assert overlap_interpolated_mm(lips, lip, faces, AXIS) == pytest.approx([0.25], abs=1e-9)


def test_overlaps_of_apart_and_crossing_lips():
    apart, lip, region, faces = template(gap=3.0)
    crossed, _, _, _ = template(gap=-0.3)  # margins cross by 0.3 mm at x = 0 (both have x = 0)
    lips = np.stack([apart, crossed])
    # apart: 3 mm of clearance (the shared corners are the upper lip's); crossed: 0.3 at the middle
    assert overlap_interpolated_mm(lips, lip, faces, AXIS) == pytest.approx([-3.0, 0.3], abs=1e-9)
    assert overlap_binned_mm(lips, lip, AXIS)[1] == pytest.approx(0.3, abs=1e-9)
    assert overlap_binned_mm(lips, lip, AXIS)[0] < 0
    assert middle_gap_mm(lips, lip, AXIS) == pytest.approx([3.0, -0.3])


def test_binned_overlap_bins():
    # least lateral coordinate -20, so 0.25 mm bins have edges at 1.0 and 1.25: an upper
    # vertex at x = 1.05 (h 0.3) and a lower one at 1.20 (h 0.5) share a bin (overlap 0.2); a
    # higher lower vertex at 1.30 (h 0.9) lies in the next bin, with no upper vertex
    up = np.array([[-20.0, 5.0, 0.0], [1.05, 0.3, 0.0], [20.0, 5.0, 0.0]])
    lo = np.array([[1.20, 0.5, 0.0], [1.30, 0.9, 0.0]])
    lips = np.concatenate([up, lo])
    lip = np.array([0, 0, 0, 1, 1])
    assert overlap_binned_mm(lips, lip, AXIS) == pytest.approx([0.2])
    # probe the bin width: 0.1 mm bins put 1.05 and 1.20 apart (edges at 1.0, 1.1, 1.2)
    assert np.isnan(overlap_binned_mm(lips, lip, AXIS, bin_mm=0.1)[0])
    # 0.5 mm bins (edges 1.0, 1.5) hold all three: 0.9 - 0.3
    assert overlap_binned_mm(lips, lip, AXIS, bin_mm=0.5) == pytest.approx([0.6])


def test_visible_only_overlap_skips_the_inside():
    lips, lip, region, faces = template(gap=3.0)
    # an inside lower vertex joined to the lower margin row, reaching above the upper margin
    # at x = 0 (height 1.5 + 0 = 1.5 there; the inside vertex 2.0 at x = 0)
    k = int(np.flatnonzero((lip == 1) & (np.abs(lips[:, 0]) < 1e-9))[-1])
    lips2 = np.concatenate([lips, [[0.0, 2.0, -2.0]]])
    lip2, region2 = np.r_[lip, 1], np.r_[region, 1]
    n = len(lips)
    j = int(np.flatnonzero((lip == 1) & (np.abs(lips[:, 0] - 10) < 1e-9))[-1])
    faces2 = np.concatenate([faces, [[k, j, n]]])
    assert overlap_interpolated_mm(lips2, lip2, faces2, AXIS) == pytest.approx([0.5], abs=1e-9)
    assert overlap_interpolated_mm(lips2, lip2, faces2, AXIS, region2, visible_only=True) == \
        pytest.approx([-3.0], abs=1e-9)  # the visible lips' 3 mm of clearance


def test_measure_errors_are_one_line():
    lips, lip, region, faces = template()
    with pytest.raises(FrameInputError) as e:
        middle_gap_mm(lips[:, :2], lip, AXIS)
    assert "lips" in one_line(e) and "(T, V, 3)" in one_line(e)
    with pytest.raises(FrameInputError) as e:
        middle_gap_mm(lips, lip[:-1], AXIS)
    assert "lip:" in one_line(e)
    with pytest.raises(FrameInputError) as e:
        middle_gap_mm(lips, np.zeros_like(lip), AXIS)
    assert "both lips" in one_line(e)
    with pytest.raises(FrameInputError) as e:
        middle_gap_mm(lips, lip, np.array([[0, 0, 0], [0, 1, 0], [0, 2, 0]]))
    assert "axis" in one_line(e)
    bad = lips.copy()
    bad[3, 1] = np.nan
    with pytest.raises(FrameInputError) as e:
        mouth_width_mm(bad, lip, AXIS)
    assert "NaN" in one_line(e)
    with pytest.raises(FrameInputError) as e:
        overlap_binned_mm(lips, lip, AXIS, bin_mm=0)
    assert "bin_mm" in one_line(e) and "found 0" in one_line(e)
    with pytest.raises(FrameInputError) as e:
        overlap_interpolated_mm(lips, lip, faces + len(lips), AXIS)
    assert "faces" in one_line(e)
    with pytest.raises(FrameInputError) as e:
        middle_gap_mm(lips, lip, AXIS, visible_only=True)
    assert "region" in one_line(e)


# --------------------------------------------------------------------------- evaluation

FPS = 100
# phone, start, end (s)
PHONES = [("sil", 0.00, 0.50), ("B", 0.50, 0.56), ("AA1", 0.56, 0.70), ("M", 0.70, 0.73),
          ("UW1", 0.73, 0.90), ("W", 0.90, 0.95), ("AE1", 0.95, 1.02), ("sp", 1.02, 1.25),
          ("", 1.25, 1.50), ("P", 1.50, 1.58), ("sil", 1.58, 1.90)]


def transcript(phones=PHONES):
    return Transcript(tuple(Phone(lab, s, e, 10 + 4 * k) for k, (lab, s, e) in
                            enumerate(phones)), 0.0, phones[-1][2], "<test>")


def animation(values: dict[int, tuple[float, float]], T=190):
    """T frames at 100 fps of the template; ``values[frame] = (gap, width scale)``, other
    frames (gap 6, scale 1)."""
    frames, lip = [], None
    for k in range(T):
        g, s = values.get(k, (6.0, 1.0))
        v, lip, region, faces = template(gap=g, scale=s)
        frames.append(v)
    return np.stack(frames), lip, region, faces, np.arange(T) / FPS


# middle frames (nearest the centres): B 53, AA1 63, UW1 81 or 82 (0.815), W 92 or 93,
# AE1 98 or 99 (0.985), P 154, the joined silence 1.02-1.50 at 126, sil 0-0.5 at 25
GOOD = {53: (0.2, 1.0), 54: (0.2, 1.0), 52: (0.2, 1.0), 63: (5.0, 1.0), 81: (4.0, 0.85),
        82: (4.0, 0.85), 98: (4.0, 1.1), 99: (4.0, 1.1), 154: (0.1, 1.0), 126: (0.0, 1.0),
        25: (0.4, 1.0)}


def evaluate(values, T=190, phones=PHONES, **crit):
    lips, lip, region, faces, time = animation(values, T)
    return evaluate_articulation(transcript(phones), lips, lip, faces, AXIS, region, time,
                                 Fraction(FPS), ArticulationCriteria(**crit) if crit else None)


def test_evaluation_on_a_hand_built_utterance():
    r = evaluate(GOOD)
    assert [m.label for m in r.closures] == ["B", "P"]            # M is 30 ms < 40 ms
    assert [m.frame for m in r.closures] == [53, 154]
    assert [m.gap_mm for m in r.closures] == pytest.approx([0.2, 0.1])
    assert [m.label for m in r.open_vowels] == ["AA1"]            # AE1 is 70 ms < 80 ms
    assert r.open_vowels[0].gap_mm == pytest.approx(5.0)
    assert [m.label for m in r.rounded_vowels] == ["UW1"]         # W is not a vowel
    assert sorted(m.label for m in r.width_open_vowels) == ["AA1", "AE1"]
    # rounded width 40·0.85 = 34 mm; open median of 40 (AA1) and 44 (AE1) = 42 mm
    assert r.width_ratio == pytest.approx(34 / 42)
    # silences ≥ 400 ms: 0-0.5 (middle frame 25) and sp + "" 1.02-1.50 joined (frame 126);
    # the final 320 ms one does not count
    assert [(m.frame, m.ok) for m in r.silences] == [(25, True), (126, True)]
    assert r.overlap_interpolated_mm == pytest.approx(0.0, abs=1e-9)
    assert r.duration_s == pytest.approx(1.9)
    assert r.passes == {"closures": True, "open_vowels": True, "width_ratio": True,
                        "silences": True, "overlap": True, "duration": True}
    assert r.closure_seal_rate == 1.0 and r.all_pass


def test_evaluation_thresholds_are_probed_on_both_sides():
    # closure gap ≤ 0.5: 0.5 passes, 0.51 fails (one of two closures: 50 % < 95 %)
    assert evaluate({**GOOD, 154: (0.5, 1.0)}).passes["closures"] is True
    r = evaluate({**GOOD, 154: (0.51, 1.0)})
    assert r.passes["closures"] is False and r.closure_seal_rate == 0.5
    assert evaluate({**GOOD, 154: (0.51, 1.0)}, closure_share=0.5).passes["closures"] is True
    # open vowels ≥ 3 mm
    assert evaluate({**GOOD, 63: (3.0, 1.0)}).passes["open_vowels"] is True
    assert evaluate({**GOOD, 63: (2.99, 1.0)}).passes["open_vowels"] is False
    # width ratio ≤ 0.92: a rounded scale of 0.965 gives 38.6 / 42 = 0.919, 0.967 0.921
    assert evaluate({**GOOD, 81: (4.0, 0.965), 82: (4.0, 0.965)}).passes["width_ratio"] is True
    assert evaluate({**GOOD, 81: (4.0, 0.967), 82: (4.0, 0.967)}).passes["width_ratio"] is False
    # silences ≤ 0.5 mm, every one
    assert evaluate({**GOOD, 126: (0.5, 1.0)}).passes["silences"] is True
    assert evaluate({**GOOD, 126: (0.52, 1.0)}).passes["silences"] is False
    # overlap ≤ 0.1 mm in any frame, here one crossing frame outside every phone's middle
    assert evaluate({**GOOD, 140: (-0.095, 1.0)}).passes["overlap"] is True
    r = evaluate({**GOOD, 140: (-0.105, 1.0)})
    assert r.passes["overlap"] is False
    assert r.overlap_binned_mm == pytest.approx(0.105) and r.overlap_interpolated_mm == \
        pytest.approx(0.105)
    # the animation lasts the transcript: ceil(1.9 · 100) = 190 frames, not 189 nor 191
    assert evaluate(GOOD, T=189).passes["duration"] is False
    assert evaluate(GOOD, T=191).passes["duration"] is False


def test_evaluation_of_what_a_transcript_lacks_is_none():
    r = evaluate({}, T=50, phones=[("sil", 0.0, 0.2), ("S", 0.2, 0.3), ("sil", 0.3, 0.5)])
    assert r.passes["closures"] is None and r.passes["open_vowels"] is None
    assert r.passes["width_ratio"] is None and r.passes["silences"] is None
    assert r.passes["duration"] is True and r.closure_seal_rate is None


def test_evaluation_errors():
    lips, lip, region, faces, time = animation({}, 190)
    with pytest.raises(FrameInputError) as e:
        evaluate_articulation(transcript(), lips, lip, faces, AXIS, region, time[:-1], FPS)
    assert "time" in one_line(e)
    with pytest.raises(TranscriptError) as e:
        evaluate_articulation(transcript(), lips, lip, faces, AXIS, region, time, FPS,
                              classes=["bilabial"])
    assert "classes" in one_line(e)
    with pytest.raises(ConfigError) as e:
        ArticulationCriteria(closure_gap_mm=-1)
    assert "closure_gap_mm" in one_line(e)
    with pytest.raises(ConfigError) as e:
        ArticulationCriteria(closure_share=1.5)
    assert "closure_share" in one_line(e)


@pytest.mark.parametrize("label,phoneset,vowel", [
    ("UW1", "arpabet", True), ("OW0", "arpabet", True), ("W", "arpabet", False),
    ("ʉː", "ipa", True), ("oʊ", "ipa", True), ("w", "ipa", False), ("kʷ", "ipa", False),
    ("u:", "sampa", True), ("w", "sampa", False),
])
def test_rounded_vowels(label, phoneset, vowel):
    assert is_rounded_vowel(label, phoneset) is vowel


def test_lateral_height_in_the_axis_frame():
    # origin (1, 2, 3), up along z, front along x: side = z × x = y
    axis = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 2.0], [5.0, 0.0, 0.0]])
    lat, h = lateral_height(np.array([[4.0, 7.0, 5.5], [1.0, 2.0, 3.0]]), axis)
    assert lat == pytest.approx(np.array([[5.0, 0.0]]))
    assert h == pytest.approx(np.array([[2.5, 0.0]]))
    with pytest.raises(FrameInputError) as e:
        lateral_height(np.zeros((2, 3)), axis[:2])
    assert "axis" in one_line(e)


# --------------------------------------------------------------------------- contact line

def section_lips(upper, lower):
    """Lips as sections of 3 samples (outer, margin, inner; the inner one not visible), the
    margin heights given per section: ``upper`` / ``lower`` lists of (x, margin height).  The
    upper list's first and last sections are the corners (labelled upper).  The inner samples
    lie 2 mm beyond the margin (into the other lip): the measure must read the margins only."""
    verts, lip, region, section = [], [], [], []
    for label, secs in ((0, upper), (1, lower)):
        sign = 1.0 if label == 0 else -1.0
        for x, h in secs:
            s = len(set(section))
            for m, (dh, vis) in enumerate(((sign * 1.0, 0), (0.0, 0), (-sign * 2.0, 1))):
                verts.append((x, h + dh, -float(m)))
                lip.append(label)
                region.append(vis)
                section.append(s)
    return np.array(verts), np.array(lip), np.array(region), np.array(section)


def test_contact_line_gap_sees_slits_between_sections():
    """Oracles by construction (corners at x = ±10: the middle two thirds are |x| ≤ 6.67)."""
    from liptorch.speech.measure import contact_line_gap_mm

    ux = np.arange(-10.0, 10.5, 2.0)                 # upper sections, corners included
    lx = np.arange(-9.0, 9.5, 2.0)                   # lower sections between them
    flat_u = [(x, 1.0) for x in ux]
    flat_l = [(x, 1.0) for x in lx]
    # margins on one level line: closed along the whole line
    v, lip, reg, sec = section_lips(flat_u, flat_l)
    assert contact_line_gap_mm(v, lip, AXIS, reg, sec) == pytest.approx([0.0], abs=1e-12)
    # one lower margin 0.4 mm low at x = 1: the slit is 0.4 mm there
    low = [(x, 0.6 if x == 1.0 else 1.0) for x in lx]
    v, lip, reg, sec = section_lips(flat_u, low)
    assert contact_line_gap_mm(v, lip, AXIS, reg, sec) == pytest.approx([0.4])
    # the upper margin 0.3 mm high at x = 0 only: every lower margin touches the upper line's
    # vertices' height, the middle-third vertex gap is 0, the contact line shows 0.3 mm
    high = [(x, 1.3 if x == 0.0 else 1.0) for x in ux]
    v, lip, reg, sec = section_lips(high, flat_l)
    assert contact_line_gap_mm(v, lip, AXIS, reg, sec) == pytest.approx([0.3])
    assert middle_gap_mm(v[reg == 0], lip[reg == 0], AXIS) == pytest.approx([0.0])
    # a slit at x = 9 lies outside the middle two thirds (and inside it with middle=(0, 1)):
    # the chord from x = 7 (gap 0) to 9 (gap 0.5) reaches 0.5 · (8.33 − 7) / 2 at 8.33
    edge = [(x, 0.5 if x == 9.0 else 1.0) for x in lx]
    v, lip, reg, sec = section_lips(flat_u, edge)
    assert contact_line_gap_mm(v, lip, AXIS, reg, sec) == pytest.approx([0.0], abs=1e-12)
    assert contact_line_gap_mm(v, lip, AXIS, reg, sec, middle=(0.0, 1.0)) == pytest.approx([0.5])
    # batched == looped
    both = np.stack([section_lips(flat_u, low)[0], section_lips(high, flat_l)[0]])
    assert contact_line_gap_mm(both, lip, AXIS, reg, sec) == pytest.approx([0.4, 0.3])


def test_contact_line_gap_refusals():
    from liptorch.speech.measure import contact_line_gap_mm

    v, lip, reg, sec = section_lips([(x, 1.0) for x in (-4.0, 0.0, 4.0)], [(-2.0, 1.0), (2.0, 1.0)])
    with pytest.raises(FrameInputError, match="region: expected the") as e:
        contact_line_gap_mm(v, lip, AXIS, None, sec)
    one_line(e)
    with pytest.raises(FrameInputError, match=r"section: expected shape \(15,\)"):
        contact_line_gap_mm(v, lip, AXIS, reg, sec[:-1])
    with pytest.raises(FrameInputError, match="middle: expected"):
        contact_line_gap_mm(v, lip, AXIS, reg, sec, middle=(0.6, 0.4))
