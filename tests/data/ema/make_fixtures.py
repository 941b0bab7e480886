"""Make the articulography fixtures: a synthetic talker saying "the bob" in the Haskins IEEE
MVIEW layout (``scipy.io.savemat``), with the real files' quirks: 44.1 kHz float32 audio, ARPAbet
phones with stress digits, ``sp`` silences, sensor SIGNAL (T, 6) at 100 Hz with NaN dropouts
(a 3-sample one in LL: interpolated; ``ema_long_dropout.mat``: a 12-sample one in UL, refused),
plus the same tracks as a CSV (``ema_tracks.csv``: empty and NaN cells for the dropout).

    .venv/bin/python tests/data/ema/make_fixtures.py

The lip aperture |UL − LL| has known closures: 20 mm open, 12 mm at the lowest, entering the
closure at the two B phones' starts and leaving it at their ends (cosine ramps of 40 ms).
"""
from pathlib import Path

import numpy as np
import scipy.io

HERE = Path(__file__).resolve().parent
RATE, AUDIO_RATE = 100, 44100
PHONES = [("sp", 0.0, 0.10), ("DH", 0.10, 0.15), ("AH0", 0.15, 0.20), ("B", 0.20, 0.30),
          ("AA1", 0.30, 0.45), ("B", 0.45, 0.53), ("sp", 0.53, 0.60)]
WORDS = [("sp", 0.0, 0.10), ("THE", 0.10, 0.20), ("BOB", 0.20, 0.53), ("sp", 0.53, 0.60)]
OPEN_MM, CLOSED_MM, RAMP_S = 20.0, 12.0, 0.04


def aperture(t: np.ndarray) -> np.ndarray:
    """The fixture's |UL − LL| (mm): closed within each B, cosine ramps outside it."""
    a = np.full_like(t, OPEN_MM)
    for label, s, e in PHONES:
        if label != "B":
            continue
        u = np.clip((s - t) / RAMP_S, 0, 1)             # before: 1 far, 0 at s
        w = np.clip((t - e) / RAMP_S, 0, 1)             # after: 0 at e
        k = np.where(t < s, 0.5 - 0.5 * np.cos(np.pi * u), np.where(t > e, 0.5 - 0.5 * np.cos(np.pi * w), 0.0))
        a = np.minimum(a, CLOSED_MM + (OPEN_MM - CLOSED_MM) * k)
    return a


def tracks() -> dict[str, np.ndarray]:
    t = np.arange(int(0.6 * RATE)) / RATE
    ap = aperture(t)
    ul = np.stack([np.full_like(t, 10.0), 0.5 * ap, np.full_like(t, 5.0)], 1)
    ll = np.stack([np.full_like(t, 10.0), -0.5 * ap, np.full_like(t, 5.0)], 1)
    jaw = ll - [0.0, 8.0, 0.0]
    tt = ul + [-50.0, -5.0, 0.0]
    return {"TT": tt, "UL": ul, "LL": ll, "JAW": jaw}


def _segs(items):
    a = np.zeros(len(items), dtype=[("LABEL", "O"), ("OFFS", "O")])
    for i, (lab, s, e) in enumerate(items):
        a[i] = (lab, np.array([s, e]))
    return a


def write_mat(path: Path, sensors: dict[str, np.ndarray]) -> None:
    fields = ["NAME", "SRATE", "SIGNAL", "SOURCE", "SENTENCE", "WORDS", "PHONES", "LABELS"]
    ch = np.zeros(1 + len(sensors), dtype=[(f, "O") for f in fields])
    n = np.arange(int(0.6 * AUDIO_RATE))
    audio = (np.round(3000 * np.sin(2 * np.pi * 220 * n / AUDIO_RATE)) / 32768).astype(np.float32)
    ch[0] = ("AUDIO", AUDIO_RATE, audio, "synthetic", "The bob.", _segs(WORDS), _segs(PHONES),
             np.zeros((0, 0)))
    for i, (name, xyz) in enumerate(sensors.items(), start=1):
        sig = np.concatenate([xyz, np.zeros((len(xyz), 3))], axis=1).astype(np.float32)
        sig[np.isnan(xyz).any(axis=1)] = np.nan
        ch[i] = (name, RATE, sig, "synthetic", np.zeros((0, 0)), np.zeros((0, 0)),
                 np.zeros((0, 0)), np.zeros((0, 0)))
    scipy.io.savemat(str(path), {"bob_token": ch}, do_compression=True)


def main() -> None:
    s = tracks()
    s["LL"][40:43] = np.nan                       # 30 ms: interpolated
    write_mat(HERE / "ema_bob.mat", s)
    long = tracks()
    long["UL"][20:32] = np.nan                    # 120 ms: refused
    write_mat(HERE / "ema_long_dropout.mat", long)
    rows = ["# synthetic talker, 'the bob'; mm", "time_s," + ",".join(
        f"{n}_{c}" for n in ("UL", "LL") for c in "xyz")]
    t = np.arange(len(s["UL"])) / RATE
    for k in range(len(t)):
        cells = [f"{t[k]:.2f}"] + ["" if np.isnan(v) else f"{v:.4f}"
                                   for n in ("UL", "LL") for v in s[n][k]]
        if k == 41:
            cells[4] = "NaN"
        rows.append(",".join(cells))
    (HERE / "ema_tracks.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
