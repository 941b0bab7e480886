"""``liptorch fit``: adapt the lip model to a speaker's scan (the ATR method, section 3)."""
from __future__ import annotations

import json



def add_parser(sub) -> None:
    p = sub.add_parser("fit", help="fit the lip model to a scan (speaker adaptation)")
    p.add_argument("--scan", required=True, help="scan mesh (.ply/.obj) or range image (.npz)")
    p.add_argument("--units", "--scan-units", dest="scan_units", default=None,
                   choices=("auto", "mm", "cm", "m"),
                   help="units of a mesh scan (default: the contour file's 'units', e.g. those of "
                        "`liptorch register`, which writes in the scan's units; auto: from the "
                        "mesh's extent; --scan-units is the old spelling)")
    p.add_argument("--contours", required=True, help="liptorch-contours/1 JSON of the scan")
    p.add_argument("-o", "--output", required=True, help="speaker file (.pt)")
    p.add_argument("--optimizer", choices=("autograd", "nelder-mead"), default="autograd")
    p.add_argument("--depth-mm", type=float, default=12.0)
    p.add_argument("--prior", choices=("learned", "atr", "seed"), default="learned",
                   help="what the lips are where the scan cannot see: 'learned' (the default: the learned lip "
                        "prior's mean control points shape the inside of the mouth, which the fit leaves there) or "
                        "'atr' (the ATR method's fixed MRI-drawn profile and an isotropic pull toward it; "
                        "'seed' is the old spelling)")
    p.add_argument("--texture", help="the scan's cylindrical texture image (PNG), kept in the speaker file")
    p.add_argument("--report", help="write the fit report (JSON)")
    p.add_argument("--plot", help="write a figure of the fit (PNG)")
    p.set_defaults(func=run)


#: Accepted suffixes of the outputs: the speaker file, the report, the figure.
SPEAKER_SUFFIXES = (".pt",)
REPORT_SUFFIXES = (".json",)
PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def run(a) -> None:
    from ..io.outputs import output_group, write_text_atomic

    import torch

    from ._common import check_number
    from ..geometry.contours import load_contours
    from ..errors import ConfigError
    from ..io.outputs import check_output_file
    from ..fitting.fit import FitSettings, fit_speaker
    from ..geometry.model import LipConfig
    from ..fitting.scanio import load_scan
    from ..fitting.speaker import Speaker, save_speaker

    # every output path and input is checked before the fit starts: a bad --plot or --report
    # must not cost a fit, nor leave the speaker file written
    out = check_output_file(a.output, arg="-o", suffixes=SPEAKER_SUFFIXES)
    outs = {out.resolve()}
    for arg, path, suffixes in (("--report", a.report, REPORT_SUFFIXES), ("--plot", a.plot, PLOT_SUFFIXES)):
        if path is not None:
            p = check_output_file(path, arg=arg, suffixes=suffixes)
            if p.resolve() in outs:
                raise ConfigError(f"{arg}: expected a file other than the other outputs, got {path}")
            outs.add(p.resolve())
    check_number("--depth-mm", a.depth_mm, 0.0, 100.0, lo_open=True)
    # LipConfig (and the speaker file) keep the value 'seed' for the ATR method's profile
    config = LipConfig(depth_mm=a.depth_mm, control_prior="learned" if a.prior == "learned" else "seed")
    settings = FitSettings(optimizer=a.optimizer, prior="learned" if a.prior == "learned" else "fixed")
    contours = load_contours(a.contours)
    scan_units = a.scan_units
    if scan_units is None:  # the contour file is in the scan's units (`liptorch register` writes it so)
        from pathlib import Path

        try:
            scan_units = json.loads(Path(a.contours).read_text()).get("units", "mm")
        except (OSError, ValueError, AttributeError):
            scan_units = "mm"  # load_contours above has read it; anything odd there was refused
        scan_units = scan_units if scan_units in ("mm", "cm", "m") else "mm"
    scan = load_scan(a.scan, scan_units, refuse_metres=a.scan_units is None and scan_units == "mm")
    texture = load_texture(a.texture) if a.texture else None
    from tqdm import tqdm

    slow = a.optimizer == "nelder-mead"  # the autograd fit takes well under a second
    with tqdm(total=config.layout.n_sections, unit="section", desc="Nelder–Mead", disable=None if slow else True,
              leave=False) as bar:
        result = fit_speaker(scan, contours, config, settings, progress=bar.update)
    if not bool(torch.isfinite(result.params).all()):
        raise ConfigError(f"fit: the fit of {a.scan} gave NaN/inf parameters in "
                          f"{int((~torch.isfinite(result.params)).any(-1).sum())} sections (a degenerate scan?)")
    rep = result.report
    report_text = json.dumps(rep, indent=1) if a.report else None
    with output_group():  # the speaker file, the report and the figure: all or none
        save_speaker(out, Speaker(contours, config, result.params, result.start, result.report, texture))
        if a.report:
            write_text_atomic(a.report, report_text)
        if a.plot:
            from ..fitting.plot import plot_fit

            plot_fit(a.plot, result, result.geometry, config.layout.x().numpy(), config.layout.kind().numpy())
    print(f"wrote {a.output}: {rep['covered_sections']}/{rep['sections']} sections fitted "
          f"({a.optimizer}, {a.prior} prior), median residual {rep['residual_rms_mm_median']:.3f} mm "
          f"(thickness only {rep['residual_rms_mm_thickness_median']:.3f} mm); targets {rep['targets_s']:.2f} s, "
          f"optimisation {rep['optimize_s']:.2f} s"
          + (f"; uncovered sections {rep['uncovered_sections']}" if rep["uncovered_sections"] else ""))


#: Largest texture image (pixels) `fit --texture` reads: 16384 × 16384 / 4 (PIL's bomb limit is
#: about 179 million pixels; a cylindrical scan texture is a few megapixels).
MAX_TEXTURE_PIXELS = 64 << 20


def load_texture(path: str):
    """The scan's cylindrical texture as an (H, W, 3) uint8 array; a one-line ConfigError if the file
    is not a readable image, or claims more than MAX_TEXTURE_PIXELS (checked before decoding)."""
    import struct
    import zlib
    from pathlib import Path

    import numpy as np
    from PIL import Image, UnidentifiedImageError

    from ..errors import ConfigError

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"--texture: expected an image file, got {'a folder' if p.is_dir() else 'no file'} {path}")
    try:
        with Image.open(p) as im:
            w, h = im.size
            if w * h > MAX_TEXTURE_PIXELS or w < 1 or h < 1:
                raise ConfigError(f"--texture: expected an image of at most {MAX_TEXTURE_PIXELS} pixels, got "
                                  f"{w} × {h} in {path}")
            im.load()
            rgb = np.asarray(im.convert("RGB"))
    except ConfigError:
        raise
    except (OSError, UnidentifiedImageError, SyntaxError, ValueError, EOFError, struct.error, zlib.error,
            Image.DecompressionBombError, IndexError, TypeError, KeyError) as exc:
        raise ConfigError(f"--texture: expected a readable image file, got {path} "
                          f"({type(exc).__name__}: {' '.join(str(exc).split())[:100]})") from None
    return np.ascontiguousarray(rgb, dtype=np.uint8)
