"""``liptorch register``: fit the ICT face model to a scan of your own talker → its lip contours."""
from __future__ import annotations


def add_parser(sub) -> None:
    s = sub.add_parser("register", help="fit the ICT face model to a face scan: face.ply, contours.json, "
                                        "identity.json, register.json")
    s.add_argument("scan", help="the scan: a mesh (.ply/.obj/.stl/.off) or a range image (.npz)")
    src = s.add_mutually_exclusive_group()
    src.add_argument("--ict-npz", help="packed ICT Face Model npz (default: the model shipped with liptorch)")
    src.add_argument("--facekit", help="ICT-FaceKit checkout (FaceXModel/*.obj)")
    s.add_argument("--landmarks", help="iBUG-68 (or 51-point) landmarks of the scan: .npy, .txt, .json "
                                       "or MeshLab PickPoints .pp, in the scan's units")
    s.add_argument("--units", default="auto", choices=("auto", "mm", "cm", "m"),
                   help="units of the scan's numbers (auto: from its size)")
    s.add_argument("-o", "--output", required=True, help="output folder")
    s.set_defaults(func=run)


def load_model(ict_npz, facekit):
    """The ICT model of --ict-npz / --facekit, else the one shipped with liptorch."""
    from ..sources.ict import ICTModel

    if ict_npz:
        return ICTModel.from_npz(ict_npz)
    if facekit:
        return ICTModel.from_facekit(facekit)
    from ..sources.ict.packaged import load_packaged

    return load_packaged()


def run(a) -> None:
    from tqdm import tqdm

    from ..io.outputs import check_output_dir, check_output_file, output_folder
    from ..registration.files import OUTPUT_NAMES, write_registration
    from ..registration.pipeline import register_file

    out = check_output_dir(a.output, arg="-o")
    for name in OUTPUT_NAMES:
        check_output_file(out / name, arg="-o")
    model = load_model(a.ict_npz, a.facekit)
    stages = ("pose", "coefficients", "non-rigid", "contours")
    with tqdm(total=len(stages), desc="register", unit="stage", leave=False, disable=None) as bar:
        res = register_file(a.scan, model, a.units, a.landmarks,
                            progress=lambda stage: (bar.set_postfix_str(stage), bar.update(1)))
    with output_folder(out):  # all files or none
        paths = write_registration(out, res.registration, res.units, res.contours, res.report)
    r = res.report
    print(f"registered {a.scan} ({res.units}): core RMS {r['core_rms_mm']:.2f} mm, lips RMS "
          f"{r['regions']['lips']['rms_mm'] or float('nan'):.2f} mm, yaw {r['pose']['yaw_deg']:.1f}°, "
          f"pitch {r['pose']['pitch_deg']:.1f}°, {r['time_s']:.1f} s")
    for k, p in paths.items():
        print(f"{k}: {p}")
