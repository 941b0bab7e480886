"""The MFA-style TextGrid writer: what it writes reads back with liptorch's TextGrid reader."""
import pytest

from liptorch.speech.errors import TranscriptError
from liptorch.speech.textgrid_writer import Interval, textgrid_text, write_textgrid
from liptorch.speech.transcripts import parse_textgrid, read_textgrid


def test_round_trip_fills_gaps_with_silence(tmp_path):
    words = [(0.2, 0.5, "DON'T"), Interval(0.5, 0.9, "BREAK")]
    phones = [(0.2, 0.3, "D"), (0.3, 0.42, "OW1"), (0.42, 0.5, "N"), (0.5, 0.62, "B"),
              (0.62, 0.7, "R"), (0.7, 0.82, "EY1"), (0.82, 0.9, "K")]
    path = tmp_path / "a.TextGrid"
    write_textgrid(path, {"words": words, "phones": phones}, xmax=1.25)
    raw = path.read_bytes()
    assert not raw.startswith(b"\xef\xbb\xbf")
    grid = raw.decode("utf-8")
    assert grid.count('class = "IntervalTier"') == 2 and "xmax = 1.25" in grid
    assert grid.count('text = ""') == 4  # both tiers: silence before 0.2 and after 0.9
    t = read_textgrid(path, tier="phones")
    spoken = [(p.label, p.start_s, p.end_s) for p in t.phones if p.label]
    assert spoken == [(lab, pytest.approx(s), pytest.approx(e)) for s, e, lab in phones]
    assert t.xmin == 0.0 and t.xmax == pytest.approx(1.25)


def test_touching_silences_merge_and_the_last_interval_reaches_xmax():
    text = textgrid_text({"phones": [(0.1, 0.2, ""), (0.2, 0.3, ""), (0.3, 0.5 - 1e-12, "P")]},
                         xmax=0.5)
    t = parse_textgrid(text, tier="phones")
    assert [(p.label, round(p.start_s, 9), round(p.end_s, 9)) for p in t.phones] == [
        ("", 0.0, 0.3), ("P", 0.3, 0.5)]


def test_quotes_in_labels_are_escaped():
    t = parse_textgrid(textgrid_text({"phones": [(0.0, 0.4, 'say "hi"')]}, xmax=0.4),
                       tier="phones")
    assert t.phones[0].label == 'say "hi"'


@pytest.mark.parametrize("tiers, xmax, match", [
    ({"phones": [(0.3, 0.2, "P")]}, 1.0, "start < end"),
    ({"phones": [(0.1, 0.4, "P"), (0.3, 0.5, "B")]}, 1.0, "inside"),
    ({"phones": [(0.1, 1.4, "P")]}, 1.0, "inside"),
    ({"phones": [(0.1, 0.2, "P\nQ")]}, 1.0, "one line"),
    ({"phones": [(0.1, float("nan"), "P")]}, 1.0, "finite"),
    ({"phones": [(0.1, 0.2)]}, 1.0, "expected an Interval"),
    ({}, 1.0, "at least one tier"),
    ({"phones": []}, 0.0, "xmax"),
])
def test_bad_tiers_are_refused_in_one_line(tiers, xmax, match):
    with pytest.raises(TranscriptError, match=match) as info:
        textgrid_text(tiers, xmax)
    assert "\n" not in str(info.value)
