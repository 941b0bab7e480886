"""``liptorch fit``: adapt the lip model to a speaker's scan (seed section 3)."""
from __future__ import annotations

import json

from ..fileio import write_text_atomic


def add_parser(sub) -> None:
    p = sub.add_parser("fit", help="fit the lip model to a scan (speaker adaptation)")
    p.add_argument("--scan", required=True, help="scan mesh (.ply/.obj) or range image (.npz)")
    p.add_argument("--scan-units", default="mm", choices=("mm", "cm", "m"), help="units of a mesh scan")
    p.add_argument("--contours", required=True, help="liptorch-contours/1 JSON of the scan")
    p.add_argument("-o", "--output", required=True, help="speaker file (.pt)")
    p.add_argument("--optimizer", choices=("autograd", "nelder-mead"), default="autograd")
    p.add_argument("--depth-mm", type=float, default=12.0)
    p.add_argument("--texture", help="the scan's cylindrical texture image (PNG), kept in the speaker file")
    p.add_argument("--report", help="write the fit report (JSON)")
    p.add_argument("--plot", help="write a figure of the fit (PNG)")
    p.set_defaults(func=run)


def run(a) -> None:
    from ..contours import load_contours
    from ..fit import FitSettings, fit_speaker
    from ..model import LipConfig
    from ..scanio import load_scan
    from ..speaker import Speaker, save_speaker

    contours = load_contours(a.contours)
    scan = load_scan(a.scan, a.scan_units)
    config = LipConfig(depth_mm=a.depth_mm)
    from tqdm import tqdm

    slow = a.optimizer == "nelder-mead"  # the autograd fit takes well under a second
    with tqdm(total=config.layout.n_sections, unit="section", desc="Nelder–Mead", disable=None if slow else True,
              leave=False) as bar:
        result = fit_speaker(scan, contours, config, FitSettings(optimizer=a.optimizer), progress=bar.update)
    texture = None
    if a.texture:
        import numpy as np
        from PIL import Image, UnidentifiedImageError

        from ..errors import ConfigError

        try:
            texture = np.asarray(Image.open(a.texture).convert("RGB"))
        except (OSError, UnidentifiedImageError) as exc:
            raise ConfigError(f"texture: expected an image file, got {a.texture} ({exc})") from None
    save_speaker(a.output, Speaker(contours, config, result.params, result.start, result.report, texture))
    rep = result.report
    if a.report:
        write_text_atomic(a.report, json.dumps(rep, indent=1))
    if a.plot:
        from ..fitplot import plot_fit

        plot_fit(a.plot, result, result.geometry, config.layout.x().numpy(), config.layout.kind().numpy())
    print(f"wrote {a.output}: {rep['covered_sections']}/{rep['sections']} sections fitted "
          f"({a.optimizer}), median residual {rep['residual_rms_mm_median']:.3f} mm "
          f"(thickness only {rep['residual_rms_mm_thickness_median']:.3f} mm); targets {rep['targets_s']:.2f} s, "
          f"optimisation {rep['optimize_s']:.2f} s"
          + (f"; uncovered sections {rep['uncovered_sections']}" if rep["uncovered_sections"] else ""))

