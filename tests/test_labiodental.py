"""The labiodental constraint (liptorch.animation.labiodental): /f v/ frames bring the lower lip's
top under and behind the upper incisors' edge, on the ICT fixture speaker (identity 3, its
virtual scan and fit, 30 postures + the viseme postures, 10 components), through the Python API
under `liptorch speak` and through the CLI's speak.json.

The oracle of the edge is independent of the module's: the upper teeth are the teeth vertices
that no ICT expression mode moves (the module uses the motion PCA's components), and the lower
lip's top is measured here on the output lips.
"""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import ict_cli_speaker
from liptorch.cli import main
from liptorch.errors import ConfigError

SPEECH = Path(__file__).parent / "data" / "speech"
BOB = SPEECH / "bob_may_fool.TextGrid"
#: every test speaks through the ICT route of the command line (ict, scan, fit, postures, motion):
#: pipelines, left out of make test-fast
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return ict_cli_speaker(tmp_path_factory.mktemp("labio"), visemes=True)


@pytest.fixture(scope="module")
def rig(files):
    from liptorch.animation.animator import LipAnimator
    from liptorch.fitting.speaker import load_speaker
    from liptorch.motion.pca import load_motion
    from liptorch.speech.transcripts import read_transcript

    spk, mot = load_speaker(files / "speaker.pt"), load_motion(files / "motion.npz")
    return {"speaker": spk, "motion": mot, "animator": LipAnimator.from_speaker(spk, mot),
            "bob": read_transcript(BOB)}


@pytest.fixture(scope="module")
def spoken(rig):
    from liptorch.speaking.utterance import SpeakSettings, speak

    on = speak(rig["speaker"], rig["motion"], [rig["bob"]], SpeakSettings(fps=60))[0]
    off = speak(rig["speaker"], rig["motion"], [rig["bob"]],
                SpeakSettings(fps=60, labiodental=False))[0]
    return on, off


def frame_axes(animator):
    o, u, f = (t.double().numpy() for t in (animator.origin, animator.up, animator.front))
    return o, u, f, np.cross(u, f)


def upper_incisor_edge(motion, animator):
    """The oracle: upper teeth = teeth vertices no ICT expression mode moves; the edge is the
    lowest of them within 5 mm of the midline and 3 mm of the front-most, in the mean face."""
    a, b = motion.regions["teeth"]
    still = motion.expression_modes[:, a:b].norm(dim=-1).amax(0).numpy() < 1e-6
    o, u, f, side = frame_axes(animator)
    x = motion.mean.double().numpy()[a:b][still] - o
    mid = np.abs(x @ side) < 5.0
    x = x[mid]
    band = x @ f > (x @ f).max() - 3.0
    i = np.argmin(np.where(band, x @ u, np.inf))
    return float(x[i] @ u), float(x[i] @ f)


def lower_lip_top(lips, animator, frame):
    """Height and front (mm) of the lower lip's highest visible vertex in the middle third."""
    o, u, f, side = frame_axes(animator)
    vis = animator.region.numpy() == 0
    lower = animator.lip.numpy() == 1
    x = np.asarray(lips[frame], np.float64) - o
    th = np.arctan2(x @ side, x @ f)
    lo, hi = th[vis].min(), th[vis].max()
    mid = vis & lower & (th > lo + (hi - lo) / 3) & (th < lo + 2 * (hi - lo) / 3)
    i = np.flatnonzero(mid)[np.argmax((x @ u)[mid])]
    return float(x[i] @ u), float(x[i] @ f)


def test_incisor_edge_is_the_upper_incisors_lowest_front_point(rig):
    from liptorch.animation.labiodental import incisor_edge

    edge = incisor_edge(rig["motion"], rig["animator"])
    h, f = upper_incisor_edge(rig["motion"], rig["animator"])
    assert edge.height == pytest.approx(h, abs=1e-4) and edge.front == pytest.approx(f, abs=1e-4)
    a, b = rig["motion"].regions["teeth"]
    assert a <= edge.vertex < b
    # the lower teeth move with the jaw, the edge does not
    jaw = rig["motion"].expression_names.index("jawOpen")
    assert float(rig["motion"].expression_modes[jaw, edge.vertex].norm()) == 0.0
    assert float(rig["motion"].expression_modes[jaw, a:b].norm(dim=-1).max()) > 10.0
    # a face without a teeth region (the synthetic speaker's) has no edge
    toothless = replace(rig["motion"], regions={"face": rig["motion"].regions["face"]})
    assert incisor_edge(toothless, rig["animator"]) is None


def test_labiodental_frame_meets_the_incisor_edge(rig, spoken):
    """The /f/ of "fool": at each of its frames the lower lip's top lies within 1 mm under and
    behind the edge; without the correction it is 2.6-5.1 mm away, in front of it
    (probe: under_mm=1.5 puts it 1.5 mm under, outside the [0, 1] bound, and fails)."""
    on, off = spoken
    (req,) = [r for r in on.track.requests.requests if r.kind == "labiodental"]
    assert req.label == "F" and req.last_frame - req.first_frame + 1 >= 3
    h_e, f_e = upper_incisor_edge(rig["motion"], rig["animator"])
    for k in range(req.first_frame, req.last_frame + 1):
        h, f = lower_lip_top(on.lips, rig["animator"], k)
        under, behind = h_e - h, f_e - f
        assert 0.0 <= under <= 1.0 and -0.3 <= behind <= 1.0, (k, under, behind)
        assert np.hypot(under, behind) <= 1.0
        h0, f0 = lower_lip_top(off.lips, rig["animator"], k)
        assert np.hypot(h_e - h0, f_e - f0) > 2.0, k
    # the frames file's face follows the lips: its coefficients are the corrected ones
    mid = (req.first_frame + req.last_frame) // 2
    assert not np.allclose(on.frames.coeffs[mid], off.frames.coeffs[mid], atol=1e-3)
    far = [k for k in range(len(on.lips)) if abs(k - mid) > 12]
    np.testing.assert_array_equal(on.frames.coeffs[far], off.frames.coeffs[far])
    # the bilabials stay sealed, nothing penetrates
    assert all(c["gap_mm"] <= 0.5 for c in on.report["closures"])
    assert on.report["max_penetration_mm"] <= 0.1


def test_labiodental_change_fades_in_and_out(rig):
    from liptorch.animation.labiodental import LabiodentalSettings, LabiodentalTuck
    from liptorch.speech.track import utterance_track

    tr = utterance_track(rig["bob"], rig["motion"], 60)
    c = tr.coeffs.detach().float()
    req = torch.as_tensor(tr.requests.labiodental)
    tk = LabiodentalTuck(rig["animator"], rig["motion"], LabiodentalSettings(ramp_frames=3))
    change = (tk.tuck(c, req) - c).norm(dim=1).numpy()
    idx = np.flatnonzero(req.numpy())
    a, b = idx[0], idx[-1]
    assert (change[idx] > 0.1).all()
    # 3 frames on each side, shrinking away from the phone; none beyond
    assert change[a - 1] > change[a - 2] > change[a - 3] > 0 and change[b + 1] > change[b + 3] > 0
    assert change[a - 1] < change[a] and change[b + 1] < change[b]
    assert (change[:a - 3] == 0).all() and (change[b + 4:] == 0).all()
    # no request, or no teeth: unchanged
    assert torch.equal(tk.tuck(c, torch.zeros_like(req)), c)
    toothless = replace(rig["motion"], regions={"face": rig["motion"].regions["face"]})
    bare = LabiodentalTuck(rig["animator"], toothless)
    assert bare.edge is None and torch.equal(bare.tuck(c, req), c)


def test_labiodental_settings_and_inputs_are_checked(rig):
    from liptorch.animation.labiodental import LabiodentalSettings, LabiodentalTuck

    for kw, words in (({"under_mm": float("nan")}, "under_mm"), ({"iterations": 0}, "iterations"),
                      ({"ridge": 0.0}, "ridge"), ({"ramp_frames": -1}, "ramp_frames")):
        with pytest.raises(ConfigError) as e:
            LabiodentalSettings(**kw)
        assert words in str(e.value) and "\n" not in str(e.value)
    tk = LabiodentalTuck(rig["animator"], rig["motion"])
    c = torch.zeros(5, rig["motion"].n_components)
    with pytest.raises(ConfigError) as e:
        tk.tuck(c, np.ones(4, bool))
    assert "frames" in str(e.value) and "(5,)" in str(e.value)
    with pytest.raises(ConfigError) as e:
        tk.tuck(c[:, :3], np.ones(5, bool))
    assert "coeffs" in str(e.value)


def test_speak_json_reports_the_labiodentals(files, tmp_path):
    out, rep = tmp_path / "s.npz", tmp_path / "s.json"
    assert main(["speak", str(files / "speaker.pt"), str(files / "motion.npz"), "--textgrid",
                 str(BOB), "-o", str(out), "--report", str(rep)]) == 0
    doc = json.loads(rep.read_text())
    assert doc["labiodentals_requested"] == 1 and len(doc["labiodentals"]) == 1
    (lab,) = doc["labiodentals"]
    assert lab["label"] == "F" and lab["frames"][0] <= lab["middle_frame"] <= lab["frames"][1]
    assert 0 <= lab["under_mm"] <= 1 and lab["edge_distance_mm"] <= 1.0
    assert set(doc["incisor_edge"]) == {"height_mm", "front_mm", "vertex"}


@pytest.mark.parametrize("fps", [60, 100])
def test_no_twitch_at_labiodentals_and_viseme_changes(rig, fps):
    """On realistic MFA TextGrids (an /f/ + /b/ + /m/ sentence, a long /b m/ one) at 60 and
    100 fps, the gap at the middle of the mouth changes no faster than a talker's fastest lip
    motion (250 mm/s) between any two frames of one closure strength: labiodental corrections,
    contact switching and viseme changes (the frames where a seal ramps in or out are timed
    upstream, by the seal ramp and the closure gestures).  The labiodental correction fades
    over ``ramp_ms``: with 3 frames at 100 fps (``ramp_ms=0``) the lip left the incisors at
    277 mm/s on this fixture's speaker (290 mm/s on ICT identity 4242; the probe: ``ramp_ms=0``
    fails here at 100 fps)."""
    from liptorch.speaking.utterance import SpeakSettings, speak_files
    from liptorch.speech.measure import middle_gap_mm

    grids = [SPEECH / "mfa_warm_coat_ipa_long_utf8bom.TextGrid", BOB]
    for u in speak_files(rig["speaker"], rig["motion"], grids, settings=SpeakSettings(fps=fps)):
        f = u.frames
        speed = np.abs(np.diff(middle_gap_mm(f.lips, f.lip, f.axis))) * fps
        same = u.strength[1:] == u.strength[:-1]
        assert u.track.requests.labiodental.any()
        assert speed[same].max() <= 250.0, (fps, speed[same].max(), int(np.argmax(
            np.where(same, speed, 0))))
