"""Tests of liptorch.speech.transcripts: TextGrids (long/short, UTF-8/16, MFA tiers) and .pho."""
from __future__ import annotations

import logging
import math
from pathlib import Path

import pytest

from liptorch.errors import LiptorchError
from liptorch.speech import transcripts as tr
from liptorch.speech.errors import TranscriptError
from liptorch.speech.transcripts import Phone, parse_textgrid, read_pho, read_textgrid, read_transcript

DATA = Path(__file__).parent / "data" / "speech"


def raises_one_line(match: str, fn, *args, **kw) -> str:
    with pytest.raises(TranscriptError) as info:
        fn(*args, **kw)
    msg = str(info.value)
    assert "\n" not in msg
    assert match in msg, msg
    assert isinstance(info.value, LiptorchError) and isinstance(info.value, ValueError)
    return msg


def covers(t: tr.Transcript):
    assert t.phones[0].start_s == t.xmin and t.phones[-1].end_s == t.xmax
    for a, b in zip(t.phones, t.phones[1:]):
        assert a.end_s == b.start_s and b.end_s > b.start_s


# --------------------------------------------------------------------------- good files

def test_mfa_long_arpabet_picks_the_phones_tier_and_keeps_empty_intervals():
    path = DATA / "mfa_arpa_long.TextGrid"
    t = read_textgrid(path)
    assert t.tier == "phones" and t.format == "textgrid"
    assert (t.xmin, t.xmax) == (0.0, 1.2)
    assert t.labels == ["", "B", "AA1", "B", "M", "EY1", ""]
    assert [p.start_s for p in t.phones] == [0, 0.12, 0.2, 0.36, 0.45, 0.55, 0.82]
    covers(t)
    # each phone's line is the line of its interval's xmin in the file
    lines = path.read_text().splitlines()
    for p in t.phones:
        assert lines[p.line - 1].strip() == f"xmin = {p.start_s:g}"
        assert lines[p.line + 1].strip() == f'text = "{p.label}"'
    words = read_textgrid(path, tier="words")
    assert words.labels == ["", "bob", "may", ""] and words.tier == "words"
    assert read_textgrid(path, tier="PHONES").labels == t.labels  # case-insensitive fallback


def test_mfa_short_ipa_with_bom_and_crlf():
    path = DATA / "mfa_ipa_short.TextGrid"
    assert path.read_bytes().startswith(b"\xef\xbb\xbf") and b"\r\n" in path.read_bytes()
    t = read_textgrid(path)
    assert t.tier == "phones"
    assert t.labels == ["", "mʲ", "ʌ", "ð", "ɚ", "tʰ", "ʉː", ""]
    assert t.phones[-2] == Phone("ʉː", 0.6, 0.8, t.phones[-2].line)
    assert (t.xmin, t.xmax) == (0.0, 1.1)
    covers(t)
    lines = path.read_bytes().decode("utf-8-sig").split("\r\n")
    assert all(lines[p.line - 1] == f"{p.start_s:g}" for p in t.phones)


def test_utf16_le_and_be_with_bom_read_alike(tmp_path):
    be = read_textgrid(DATA / "praat_utf16be.TextGrid")
    le = read_textgrid(DATA / "praat_utf16le.TextGrid")
    assert be.labels == ["sil", "bʲ", "ɐ", "f", "ə", "sp"] and be.tier == "segments"
    assert [(p.label, p.start_s, p.end_s, p.line) for p in be.phones] == \
        [(p.label, p.start_s, p.end_s, p.line) for p in le.phones]
    # the same text as UTF-8 without a BOM, and as UTF-16 without its BOM
    text = (DATA / "praat_utf16be.TextGrid").read_bytes()[2:].decode("utf-16-be")
    (tmp_path / "u8.TextGrid").write_bytes(text.encode("utf-8"))
    (tmp_path / "u16.TextGrid").write_bytes(text.encode("utf-16-be"))
    for name in ("u8.TextGrid", "u16.TextGrid"):
        assert read_textgrid(tmp_path / name).labels == be.labels


def test_latin1_files_as_praat_writes_them(tmp_path, caplog):
    good = (DATA / "mfa_arpa_long.TextGrid").read_bytes()
    (tmp_path / "latin1.TextGrid").write_bytes(good.replace(b'"bob"', b'"b\xf6b"'))
    with caplog.at_level(logging.WARNING, logger="liptorch.speech.transcripts"):
        words = read_textgrid(tmp_path / "latin1.TextGrid", tier="words")
    assert words.labels == ["", "böb", "may", ""]
    assert any("line 22: not UTF-8 (byte 0xf6); read as ISO Latin-1" in r.getMessage()
               for r in caplog.records)


def test_gaps_are_filled_as_silence_and_logged(caplog):
    with caplog.at_level(logging.WARNING, logger="liptorch.speech.transcripts"):
        t = read_textgrid(DATA / "gaps_short.TextGrid")
    assert [(p.label, p.start_s, p.end_s) for p in t.phones] == [
        ("", 0.0, 0.1), ("P", 0.1, 0.2), ("IY1", 0.2, 0.35), ("", 0.35, 0.45),
        ("F", 0.45, 0.6), ("", 0.6, 0.8)]
    covers(t)
    gaps = [r for r in caplog.records if "gap" in r.getMessage()]
    assert len(gaps) == 3


def test_boundaries_within_a_microsecond_snap_and_larger_gaps_do_not():
    text = (DATA / "gaps_short.TextGrid").read_text()
    near = text.replace("\n0.2\n0.35\n", "\n0.2000004\n0.35\n")  # IY1 starts 0.4 µs late
    t = parse_textgrid(near)
    assert [p.label for p in t.phones].count("") == 3 and t.phones[2].start_s == 0.2
    far = text.replace("\n0.2\n0.35\n", "\n0.200002\n0.35\n")  # 2 µs: a real gap
    assert [p.label for p in parse_textgrid(far).phones].count("") == 4


def test_tier_choice():
    base = (DATA / "mfa_arpa_long.TextGrid").read_text()
    # the only interval tier, whatever its name
    single = (DATA / "gaps_short.TextGrid").read_text().replace('"phones"', '"ipa"')
    assert parse_textgrid(single).tier == "ipa"
    # MFA with several speakers: "<speaker> - phones"
    mfa = base.replace('"words"', '"anna - words"').replace('"phones"', '"anna - phones"')
    assert parse_textgrid(mfa).tier == "anna - phones"
    two = base.replace('"phones"', '"ortho"')
    msg = raises_one_line("pass tier=NAME", parse_textgrid, two)
    assert "'words' (IntervalTier), 'ortho' (IntervalTier)" in msg
    raises_one_line("tier='segments': expected one tier of that name, found no tier",
                    parse_textgrid, base, tier="segments")
    both = base.replace('"words"', '"Phones"')
    raises_one_line("expected one phone tier, found 2", parse_textgrid, both)


def test_point_tiers_are_skipped_and_cannot_be_chosen():
    text = (DATA / "gaps_short.TextGrid").read_text()
    head, body = text.split("<exists>\n1\n")
    tg = head + '<exists>\n2\n"TextTier"\n"tones"\n0\n0.8\n1\n0.3\n"H*"\n' + body
    assert parse_textgrid(tg).tier == "phones"
    raises_one_line("expected an IntervalTier, found a TextTier", parse_textgrid, tg, tier="tones")


def test_a_praatio_misreading_is_an_error_not_a_wrong_transcript(monkeypatch):
    from praatio.utilities import textgrid_io

    real = textgrid_io.parseTextgridStr

    def shifted(data, includeEmptyIntervals=False):
        d = real(data, includeEmptyIntervals)
        tier = d["tiers"][0]
        tier["entries"] = [(s, float(e) + (0.01 if k == 1 else 0), lab)
                           for k, (s, e, lab) in enumerate(tier["entries"])]
        return d

    monkeypatch.setattr(textgrid_io, "parseTextgridStr", shifted)
    raises_one_line("line 16: praatio reads this interval as [0.2, 0.36] 'IY1', the file says [0.2, 0.35]", read_textgrid,
                    DATA / "gaps_short.TextGrid")


def test_layout_variants_praatio_reads():
    short = (DATA / "gaps_short.TextGrid").read_text()
    want = parse_textgrid(short).labels
    # no final newline (praatio alone would drop the last interval), Praat's old short header
    assert parse_textgrid(short.rstrip("\n")).labels == want
    assert parse_textgrid(short.replace('"ooTextFile"', '"ooTextFile short"')).labels == want
    long = (DATA / "mfa_arpa_long.TextGrid").read_text()
    want = parse_textgrid(long).labels
    for variant in (long.rstrip("\n"), "\n".join(x.rstrip() for x in long.splitlines()),
                    long.replace("xmin = 0 ", "xmin = -0 "),  # seen in the wild (praatio notes it)
                    long.replace('"bob"', '"b""o""b"').replace('"may"', '"may\nbe"')):
        assert parse_textgrid(variant).labels == want
    assert parse_textgrid(long, tier="words").labels == ["", "bob", "may", ""]
    quoted = parse_textgrid(long.replace('"bob"', '"b""o""b"'), tier="words")
    assert quoted.labels[1] == 'b"o"b'


def test_praatio_failures_are_one_line_errors():
    short = (DATA / "gaps_short.TextGrid").read_text()
    raises_one_line("praatio cannot parse it", parse_textgrid,
                    short.replace('"TextGrid"\n\n', '"TextGrid"\n'))  # no blank third line
    raises_one_line("re-save it from Praat", parse_textgrid,
                    "\n".join("  " + x for x in short.splitlines()) + "\n")  # indented
    # a label containing "item [" makes praatio take a short file for a long one
    text = (DATA / "gaps_short.TextGrid").read_text().replace('"IY1"', '"item [1]"')
    raises_one_line("praatio cannot parse it", parse_textgrid, text)


# --------------------------------------------------------------------------- malformed files

@pytest.mark.parametrize("name, match", [
    ("unclosed_quote.TextGrid", "line 22: unclosed quote"),
    ("overlap.TextGrid", "line 24: interval [0.2, 0.4] 'AA1' overlaps the previous one, which "
                         "ends at 0.25 s (line 20)"),
    ("xmax_lt_xmin.TextGrid", "line 21: interval 2 of 4 of tier 'phones': expected xmax ≥ xmin"),
    ("nan_time.TextGrid", "line 21: expected xmax of interval 2 of 4 of tier 'phones' to be a "
                          "finite number, found 'nan'"),
    ("truncated.TextGrid", "truncated: expected the text of interval 3 of 4 of tier 'phones' "
                           "after line 34"),
    ("outside.TextGrid", "line 28: interval [0.4, 0.7] '' lies outside its tier's range"),
])
def test_malformed_files(name, match):
    raises_one_line(match, read_transcript, DATA / name)


@pytest.mark.parametrize("edit, match", [
    (("xmax = 0.5 \ntiers?", "xmax = inf \ntiers?"), "line 5: expected the TextGrid's xmax to be "
                                                     "a finite number, found 'inf'"),
    (("xmin = 0.4 ", "xmin = --undefined-- "), "line 28: expected xmin of interval 4"),
    (("xmin = 0.1 ", "xmin = -0.1 "), "line 20: expected xmin of interval 2 of 4 of tier "
                                      "'phones' ≥ 0 s, found -0.1"),
    (("xmax = 0.2 ", "xmax = 0.1 "), "line 20: interval 'M': expected xmax > xmin, found a "
                                     "zero-length interval"),
    (("size = 4 ", "size = 5 "), "truncated: expected xmin of interval 5 of 5"),
    (("size = 4 ", "size = 2.5 "), "line 14: expected the number of entries of tier 'phones' "
                                   "(a whole number ≥ 0), found '2.5'"),
    (('"IntervalTier"', '"IntervalTeir"'), "line 10: expected tier class"),
    (('Object class = "TextGrid"', 'Object class = "Pitch 1"'), "line 2: expected Object class"),
    (("xmax = 0.5 \ntiers?", "xmax = 0 \ntiers?"), "line 5: expected the TextGrid's xmax > xmin"),
    (("xmin = 0.2 \n            xmax = 0.4", "xmin = 0.2 \n            xmax = abc"),
     "line 25: expected xmax of interval 3 of 4 of tier 'phones' (a number), found 'abc'"),
])
def test_malformed_fields(edit, match):
    text = (DATA / "overlap.TextGrid").read_text().replace("xmax = 0.25 ", "xmax = 0.2 ")
    assert parse_textgrid(text).labels == ["", "M", "AA1", ""]  # the unedited file is fine
    old, new = edit
    assert old in text
    raises_one_line(match, parse_textgrid, text.replace(old, new, 1))


def test_unreadable_files(tmp_path):
    raises_one_line("transcript file not found", read_transcript, tmp_path / "no.TextGrid")
    raises_one_line("found a directory", read_textgrid, tmp_path)
    (tmp_path / "b.TextGrid").write_bytes(b"ooBinaryFile\x08TextGrid\x00\x00")
    raises_one_line("found a Praat binary file", read_textgrid, tmp_path / "b.TextGrid")
    good = (DATA / "mfa_arpa_long.TextGrid").read_bytes()
    (tmp_path / "bad8.TextGrid").write_bytes(b"\xef\xbb\xbf" + good.replace(b'"bob"', b'"b\xf6b"'))
    raises_one_line("line 22: not valid UTF-8 (byte 0xf6) although the file starts with its "
                    "byte-order mark", read_textgrid, tmp_path / "bad8.TextGrid")
    bad16 = "\n".join(["x"] * 30).encode("utf-16-le") + b"\x00\xdc"  # a lone low surrogate
    (tmp_path / "bad16.TextGrid").write_bytes(bad16)
    raises_one_line("line 30: not valid UTF-16-LE (byte 0x00) (a BOM-less UTF-16 file",
                    read_textgrid, tmp_path / "bad16.TextGrid")
    (tmp_path / "odd.TextGrid").write_bytes((DATA / "praat_utf16be.TextGrid").read_bytes()[:-1])
    raises_one_line("truncated UTF-16 file", read_textgrid, tmp_path / "odd.TextGrid")
    (tmp_path / "j.TextGrid").write_text('{"xmin": 0, "xmax": 1, "tiers": []}')
    raises_one_line("found JSON", read_textgrid, tmp_path / "j.TextGrid")
    (tmp_path / "e.TextGrid").write_text("")
    raises_one_line("truncated: expected File type", read_textgrid, tmp_path / "e.TextGrid")
    (tmp_path / "x.lab").write_text("b aa b")
    raises_one_line("expected a .TextGrid or .pho transcript, found suffix '.lab'",
                    read_transcript, tmp_path / "x.lab")
    (tmp_path / "x.txt").write_bytes(good)
    assert read_transcript(tmp_path / "x.txt").labels[1] == "B"  # sniffed
    none = good.replace(b"tiers? <exists> \nsize = 2 ", b"tiers? <absent> ")
    none = none[:none.index(b"item []")]
    (tmp_path / "n.TextGrid").write_bytes(none)
    raises_one_line("found no tiers", read_textgrid, tmp_path / "n.TextGrid")


# --------------------------------------------------------------------------- .pho

def test_pho_with_comments_blank_lines_and_pitch_pairs():
    t = read_pho(DATA / "hello.pho")
    assert t.format == "pho" and t.tier is None
    assert t.labels == ["_", "h", "@", "l", "@U", "_", "b", "Q", "b", "_"]
    durations_ms = [120, 60, 70, 65, 180, 280, 70, 150, 80, 200]
    assert t.xmax == pytest.approx(sum(durations_ms) / 1000, abs=1e-12)
    for p, d in zip(t.phones, durations_ms):
        assert p.duration_s == pytest.approx(d / 1000, abs=1e-12)
    covers(t)
    lines = (DATA / "hello.pho").read_text().splitlines()
    assert all(lines[p.line - 1].split()[0] == p.label for p in t.phones)
    assert read_transcript(DATA / "hello.pho").labels == t.labels


@pytest.mark.parametrize("text, match", [
    ("_ 100\nb\n", "line 2: expected 'phone duration_ms"),
    ("_ 100\nb 70 10\n", "line 2: expected pitch points in pairs (position% pitch_hz), found 1"),
    ("_ 100\nb -70\n", "line 2: expected the duration of 'b' > 0 ms, found -70"),
    ("_ 100\nb 0\n", "line 2: expected the duration of 'b' > 0 ms, found 0"),
    ("_ 100\nb 7o\n", "line 2: expected the duration (ms) as a number, found '7o'"),
    ("_ nan\n", "line 1: expected the duration (ms) as a finite number, found 'nan'"),
    ("_ 100\nb 70 120 110\n", "line 2: expected a pitch position in [0, 100] %, found 120"),
    ("_ 100\nb 70 50 -3\n", "line 2: expected a pitch > 0 Hz, found -3"),
    ("; only a comment\n\n", "expected at least one phone line"),
])
def test_malformed_pho(text, match):
    raises_one_line(match, tr.parse_pho, text)


def test_pho_in_utf16_and_tier_argument(tmp_path):
    (tmp_path / "a.pho").write_bytes("\ufeff_ 100\nb 50\n".encode("utf-16-le"))
    t = read_transcript(tmp_path / "a.pho")
    assert t.labels == ["_", "b"] and math.isclose(t.xmax, 0.15)
    raises_one_line("a .pho file has no tiers", read_transcript, tmp_path / "a.pho", tier="x")


@pytest.mark.parametrize("name", ["mfa_arpa_long.TextGrid", "mfa_ipa_short.TextGrid",
                                  "praat_utf16le.TextGrid", "hello.pho"])
def test_every_truncation_is_a_one_line_error_or_a_whole_transcript(name, caplog):
    """Cut the file after every byte: never another exception, never a broken transcript."""
    data = (DATA / name).read_bytes()
    whole = read_transcript(DATA / name)
    parsed = 0
    for k in range(len(data)):
        try:
            text = tr.decode_text(data[:k], name)
            t = tr.parse_pho(text) if name.endswith(".pho") else parse_textgrid(text)
        except TranscriptError as e:
            assert "\n" not in str(e)
            continue
        parsed += 1
        covers(t)
        if not name.endswith(".pho"):  # a TextGrid prefix parses only once it is complete
            assert t.labels == whole.labels
    assert parsed >= 1 if not name.endswith(".pho") else parsed > 10


def test_missing_praatio_is_a_one_line_error(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "praatio.utilities", None)  # import fails
    raises_one_line("reading TextGrids needs praatio", read_textgrid, DATA / "gaps_short.TextGrid")
