"""Helpers shared between test modules (``from helpers.golden import compare_golden``): a test
module never imports another test module.  Fixtures every module may use live in
``tests/conftest.py``; these are imported where they are used."""
