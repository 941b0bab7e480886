"""Stimulus manifest rows with `text` and `recording` instead of `transcript`: aligned once per
distinct recording and words, the alignment's bytes in `inputs_sha256`, `stimuli --dictionary`
for every row, bad rows failing alone (liptorch.speech.align_rows)."""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import soundfile

from liptorch.cli import main

from conftest import read_index, write_manifest
from helpers.ict_frames import build_ict_frames

TOKEN = Path(__file__).parent / "data" / "align" / "bob_espeak.wav"
TEXT = "Bob will fetch the map from the boat, and we may buy five fish."
HEADER = ["name", "frames", "speaker", "motion", "coeffs", "audio", "condition", "camera",
          "transcript", "text", "recording"]


def _row(name, text, recording="", audio="bob.wav", condition="video-only", transcript=""):
    return [name, "", "speaker.pt", "motion.npz", "", audio, condition, "", transcript, text,
            recording]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    from liptorch.fitting.speaker import save_speaker
    from liptorch.motion.pca import save_motion

    d = tmp_path_factory.mktemp("align_stim")
    ict = build_ict_frames()
    save_speaker(d / "speaker.pt", ict["speaker"])
    save_motion(ict["motion"], d / "motion.npz")
    shutil.copy(TOKEN, d / "bob.wav")
    shutil.copy(TOKEN, d / "bob_copy.wav")  # the same bytes under another name
    return d


@pytest.mark.slow
def test_text_rows_align_once_and_fail_alone(folder, gl, capsys, monkeypatch):
    import liptorch.speech.align as align_mod

    d = folder
    calls = []
    real = align_mod.align
    monkeypatch.setattr(align_mod, "align", lambda audio, text, *a, **k: calls.append(
        (Path(audio).name, text)) or real(audio, text, *a, **k))
    rows = [_row("bob_vo", TEXT),                                  # recording = the row's audio
            _row("bob_dub", TEXT, recording="bob.wav", audio="", condition="video-only"),
            _row("bad_oov", "Bob yknow fetch", recording="bob.wav"),
            _row("bad_none", TEXT, recording="nope.wav"),
            _row("bad_both", TEXT, transcript="bob.TextGrid")]
    (d / "bob.TextGrid").write_text("not used")
    manifest = write_manifest(d / "manifest.csv", rows, HEADER)
    out = d / "out"
    argv = ["stimuli", str(manifest), "-o", str(out), "--size", "48x36", "--speech-fps", "10"]
    assert main(argv) == 2  # some rows failed
    idx = read_index(out)
    assert idx["bob_vo"]["status"] == "ok" and idx["bob_dub"]["status"] == "ok"
    assert float(idx["bob_vo"]["duration_s"]) == pytest.approx(
        soundfile.info(str(TOKEN)).duration, abs=0.1 + 1e-9)
    assert "yknow" in idx["bad_oov"]["error"] and "--dictionary" in idx["bad_oov"]["error"]
    assert "recording: expected an existing file" in idx["bad_none"]["error"]
    assert "text: expected a transcript or text" in idx["bad_both"]["error"]
    assert calls.count(("bob.wav", TEXT)) == 1  # one alignment for both rows
    grids = sorted((out / "alignments").glob("*.TextGrid"))
    assert len(grids) == 1 and 'name = "phones"' in grids[0].read_text()
    # a re-run: nothing aligned again, the good rows skipped
    calls.clear()
    capsys.readouterr()
    assert main(argv) == 2
    assert calls == [("bob.wav", "Bob yknow fetch")]  # only the row that failed is tried again
    assert capsys.readouterr().out.count("skipped ") == 2
    # --dictionary applies to every row: the OOV row is made, the others' checksum changes
    extra = d / "extra.dict"
    extra.write_text("yknow Y AH N OW\n")
    before = read_index(out)["bob_vo"]["inputs_sha256"]
    main(argv + ["--dictionary", str(extra)])
    after = read_index(out)
    assert after["bob_vo"]["inputs_sha256"] != before and after["bob_vo"]["status"] == "ok"
    assert "yknow" not in after["bad_oov"]["error"]  # found now (its words are not what is said)
