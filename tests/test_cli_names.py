"""Renamed options keep their old spelling: ``--identity-seed`` (ICT identity; ``--seed``),
``scan --rng-seed`` (the noise RNG; ``--seed``), ``fit --prior atr`` (the ATR method's profile;
``seed``).  Parsed the same, run the same."""
from __future__ import annotations

import pytest

from liptorch.cli import build_parser


@pytest.mark.parametrize("argv, dest", [
    (["ict", "--npz", "m.npz", "-o", "out"], "identity_seed"),
    (["postures", "--ict-npz", "m.npz", "-o", "p.npz"], "identity_seed"),
    (["scan", "mesh.ply", "-o", "s.ply"], "rng_seed"),
])
def test_new_and_old_spelling_parse_the_same(argv, dest):
    p = build_parser()
    new_flag = "--" + dest.replace("_", "-")
    a_new = p.parse_args([*argv, new_flag, "7"])
    a_old = p.parse_args([*argv, "--seed", "7"])
    assert getattr(a_new, dest) == getattr(a_old, dest) == 7
    assert vars(a_new) == vars(a_old)
    assert not hasattr(a_new, "seed")


def test_help_names_the_new_spelling(capsys):
    for cmd, flag in (("ict", "--identity-seed"), ("postures", "--identity-seed"), ("scan", "--rng-seed")):
        with pytest.raises(SystemExit):
            build_parser().parse_args([cmd, "--help"])
        assert flag in capsys.readouterr().out


def test_prior_atr_is_the_old_seed_value():
    p = build_parser()
    base = ["fit", "--scan", "s.ply", "--contours", "c.json", "-o", "x.pt"]
    assert p.parse_args([*base, "--prior", "atr"]).prior == "atr"
    assert p.parse_args([*base, "--prior", "seed"]).prior == "seed"
