"""Command-line interface: ``liptorch <command> ...`` (this module only dispatches).

One module per command (``lips``, ``synth``, ``scan``, ``ict``, ``demo``, ``fit``, ``export``,
``postures``, ``motion``, ``animate``, ``render``, ``stimuli``), each with ``add_parser(sub)``
and ``run(args)``; shared argument helpers in :mod:`liptorch.cli._common`.

Each command turns its arguments into the library's settings dataclasses and calls the library;
no argparse namespace travels further.  A :class:`~liptorch.errors.LiptorchError` is printed as
one line (``error: ...``) without a traceback and the exit status is 2.
"""
from __future__ import annotations

import argparse
import logging
import signal
import sys
import warnings

from ..errors import LiptorchError

log = logging.getLogger("liptorch")


# --------------------------------------------------------------------------- parser
class UsageError(LiptorchError):
    """A command line argparse refused (an unknown option, a missing or malformed argument)."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``error: liptorch lips: argument --depth-mm: ...`` (exit 2)."""

    def error(self, message: str):
        raise UsageError(f"{self.prog}: {message} (see {self.prog} --help)")


def _on_signal(signum, frame):
    from ..io.outputs import Terminated, note_signal

    note_signal(signum)
    raise KeyboardInterrupt if signum == signal.SIGINT else Terminated(signum)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="liptorch", description="Speaker-specific 3D lip models from range scans.")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    from . import (align, animate, demo, export, fit, ict, kinematics, lips, motion, postures, register, render,
                   scan, speak, stimuli, synth)

    # one module per command, in pipeline order
    for mod in (lips, synth, scan, ict, register, demo, fit, export, postures, motion, animate, align, speak, render,
                stimuli, kinematics):
        mod.add_parser(sub)
    return p


def run() -> None:
    """The ``liptorch`` command (and ``python -m liptorch.cli``): exit with :func:`main`'s status.

    A SIGINT/SIGTERM whose Python handler runs only after :func:`main` has restored the old
    handlers (a signal that arrived while the interrupted step was cleaning up) would otherwise
    end the process as killed by the signal (status -2) after the one-line message; once main
    has returned, its status stands.
    """
    try:
        code = main()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
    except KeyboardInterrupt:
        code = 130
    sys.exit(code)


def main(argv: list[str] | None = None) -> int:
    """Run one command; return the exit status (0, 2 for an error, 130 for SIGINT, 143 for SIGTERM).

    SIGINT and SIGTERM unwind the command (every output is written through a temporary that is
    then removed, so nothing that looks finished is left; once a signal arrived no output is
    completed even if a library swallowed the exception) and print one line.
    """
    from ..io.outputs import Terminated, note_signal, signalled

    note_signal(None)
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old[sig] = signal.signal(sig, _on_signal)
        except ValueError:  # not the main thread: leave signals alone
            pass
    code = 0
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        level = [logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)]
        logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
        with warnings.catch_warnings():
            if not args.verbose:  # numpy's overflow/invalid-value warnings on absurd input: the error says it
                warnings.simplefilter("ignore", RuntimeWarning)
            args.func(args)
    except LiptorchError as exc:
        if signalled() is None:
            print(f"error: {exc}", file=sys.stderr)
        code = 2
    except KeyboardInterrupt:
        if signalled() is None:
            note_signal(signal.SIGINT)
    except Terminated:
        if signalled() is None:
            note_signal(signal.SIGTERM)
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    got = signalled()
    if got is not None:  # also when a library swallowed the exception and the command went on
        name = "SIGINT" if got == signal.SIGINT else "SIGTERM"
        print(f"error: interrupted ({name}); no output of the interrupted step was completed", file=sys.stderr)
        return 130 if got == signal.SIGINT else 143
    return code

