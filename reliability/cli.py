"""The ``pemvbi`` command line.

Usage::

    pemvbi case show [paper|PATH] [--set KEY=VALUE ...]   # print the complete, commented case
    pemvbi case check PATH [--set KEY=VALUE ...]          # validate; print what the case implies
    pemvbi modes --case CASE [--set ...] --out DIR        # bridge modes
    pemvbi deterministic --case CASE [--set ...] --out DIR  # mean (deterministic) response
    pemvbi --version

CASE is ``paper`` (the default: the case study of Zhang et al. 2021, ``pem/data/paper.toml``),
the name of another built-in case, or the path of a TOML case file listing only what differs
from the paper case.  ``--set KEY=VALUE`` (repeatable) overrides one key after the file is read:
KEY is dotted (``analysis.speed_kmh``), VALUE is a TOML value (``300``, ``true``, ``[6, 14]``)
or a bare string (``uniform``, ``auto``).  See :mod:`pem.case` for the case-file format and the
conventions (SI units, x forward / y left / z up, wheelsets numbered from the front, left and
right as seen in the direction of travel).

Exit status: 0 on success; 2 for an error in the user's input (invalid case, a bridge whose
frequency targets the calibration cannot reach, missing or damaged input file, bad argument
value, unwritable output, an output folder another run holds: :mod:`pem.runfolder`), reported
as one line ``pemvbi: error: <message>`` on stderr with no traceback; argparse's own usage
errors also exit with 2; 130 when interrupted.  The commands that compute build the bridge and
read the PSD tables (:func:`pem.model.check_inputs`) before they create the output folder.

This module is the application layer: it parses the arguments, calls
:mod:`reliability.commands` and maps the library's errors to one line each (a
:class:`pem.case.ParameterError` names this command line's option, :data:`OPTION_OF`). It
imports the computing modules only when a command runs (:func:`computing_module`), so that
``--help``, ``--version`` and ``case show`` start without loading numba, matplotlib or the
model.

Adding a subcommand: write ``run(args) -> int | None`` and register it with :func:`command`
(or :func:`_case_runner` for "load a case, call ``reliability.commands.<func>(case, out_dir)``").
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from pem import __version__
from pem.case import CaseError, ParameterError, case_hash, case_summary, load_case, render_case
from pem.io import ensure_dir
from pem.parallel import available_cores

from .speeds import parse_speeds

__all__ = ["main", "build_parser", "command", "COMMANDS", "OPTION_OF", "computing_module"]

PROG = "pemvbi"


# --------------------------------------------------------------------------- registry


@dataclass(frozen=True)
class Command:
    """One subcommand: its path (``("case", "show")``), help, options and handler."""

    path: tuple[str, ...]
    help: str
    run: Callable[[argparse.Namespace], int | None]
    parents: tuple[argparse.ArgumentParser, ...] = ()
    configure: Callable[[argparse.ArgumentParser], None] | None = None


#: Every subcommand, in the order shown by ``pemvbi --help``.
COMMANDS: list[Command] = []

#: Help of command groups (``pemvbi case ...``).
GROUPS: dict[tuple[str, ...], str] = {("case",): "show or check a case file",
                                       ("bridge",): "the bridge's modal file"}


def command(*path: str, help: str, parents: Sequence[argparse.ArgumentParser] = (),
            configure: Callable[[argparse.ArgumentParser], None] | None = None):
    """Decorator registering ``run(args)`` as the subcommand ``pemvbi <path...>``."""

    def register(run: Callable[[argparse.Namespace], int | None]):
        COMMANDS.append(Command(tuple(path), help, run, tuple(parents), configure))
        return run

    return register


# --------------------------------------------------------------------------- common options


def _options(*adders: Callable[[argparse.ArgumentParser], None]) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(add_help=False)
    for add in adders:
        add(p)
    return p


def _add_set(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", dest="set", action="append", default=None, metavar="KEY=VALUE",
                   help="override one case key, e.g. --set analysis.speed_kmh=300 (repeatable)")


def _add_case(p: argparse.ArgumentParser) -> None:
    p.add_argument("--case", default="paper", metavar="CASE",
                   help="'paper' (default), a built-in case name or a TOML case file")


def _add_out(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, type=Path, metavar="DIR",
                   help="output directory (created if needed)")


#: --set KEY=VALUE
SET_OPTIONS = _options(_add_set)
#: --case CASE --set KEY=VALUE
CASE_OPTIONS = _options(_add_case, _add_set)
#: --out DIR
OUT_OPTIONS = _options(_add_out)


def _load(source, overrides) -> dict:
    return load_case(source, overrides or ())


def computing_module(name: str):
    """The module ``name`` (:mod:`reliability.commands`, :mod:`pem.model`, :mod:`pem.summary`),
    imported when a command that computes runs: the parser and the case commands do without
    numba, matplotlib and the model (``tests/test_layers.py`` checks which modules the command
    line's start loads)."""
    return importlib.import_module(name)


def _checked(case: dict) -> dict:
    """The case, once what its model reads besides the case is built and checked
    (:func:`pem.model.check_inputs`): a failure shows before an output folder is created."""
    computing_module("pem.model").check_inputs(case)
    return case


# --------------------------------------------------------------------------- commands


def _source_argument(p: argparse.ArgumentParser, optional: bool) -> None:
    if optional:
        p.add_argument("source", nargs="?", default="paper", metavar="paper|PATH",
                       help="'paper' (default), a built-in case name or a TOML case file")
    else:
        p.add_argument("source", metavar="PATH", help="a TOML case file (or a built-in case name)")


@command("case", "show", help="print the complete, commented case (paper.toml with changes applied)",
         parents=(SET_OPTIONS,), configure=lambda p: _source_argument(p, optional=True))
def _case_show(args: argparse.Namespace) -> int:
    sys.stdout.write(render_case(_load(args.source, args.set)))
    return 0


def _aligned(lines: Sequence[tuple[str, str]]) -> str:
    width = max((len(label) for label, _ in lines), default=0) + 1
    return "".join(f"{label + ':':<{width}} {value}\n" for label, value in lines)


@command("case", "check", help="validate a case and print what it implies",
         parents=(SET_OPTIONS,), configure=lambda p: _source_argument(p, optional=False))
def _case_check(args: argparse.Namespace) -> int:
    case = _load(args.source, args.set)
    lines = [("case", f"{args.source} (hash {case_hash(case)})")]
    if args.set:
        lines.append(("overrides", " ".join(args.set)))
    lines += case_summary(case)
    lines += list(computing_module("pem.summary").model_summary(case))
    sys.stdout.write(_aligned(lines))
    return 0


def _case_runner(name: str | tuple[str, ...], function: str, help: str) -> None:
    """Register ``pemvbi <name...> --case CASE [--set ...] --out DIR`` -> reliability.commands.<function>."""

    def run(args: argparse.Namespace) -> int:
        case = _checked(_load(args.case, args.set))
        getattr(computing_module("reliability.commands"), function)(case, ensure_dir(args.out))
        return 0

    command(*((name,) if isinstance(name, str) else name), help=help, parents=(CASE_OPTIONS, OUT_OPTIONS))(run)


_case_runner("modes", "run_modes", "compute and write the bridge modes")
_case_runner(("bridge", "export"), "run_bridge_export",
             "write the case's bridge as a modal file, DIR/bridge_modes.nc (read with bridge.source = \"modal\")")
_case_runner("deterministic", "run_deterministic",
             "compute and write the deterministic (mean) response of the train crossing the bridge")


def _whole_number(text: str, least: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a whole number >= {least}") from None
    if value < least:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a whole number >= {least}")
    return value


def _positive_int(text: str) -> int:
    return _whole_number(text, 1)


def _nonnegative_int(text: str) -> int:
    """A seed or a sample index (numpy's SeedSequence takes whole numbers >= 0)."""
    return _whole_number(text, 0)


def _parallel_options(p: argparse.ArgumentParser, workers: str) -> None:
    """--jobs (default: every core this process may use), --backend and --scheduler."""
    n = available_cores()
    p.add_argument("--jobs", type=_positive_int, default=n, metavar="J", help=f"{workers} (default: all {n} cores)")
    p.add_argument("--backend", choices=("loky", "dask"), default="loky", help="joblib backend (default loky)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="with --backend dask: the scheduler of a running dask.distributed cluster "
                        "(default: a local cluster of J workers)")


def _pem_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--speed", type=float, metavar="KMH",
                   help="train speed in km/h (same as --set analysis.speed_kmh=KMH)")
    _parallel_options(p, "parallel workers for chunks of frequencies")
    p.add_argument("--chunk-size", type=_positive_int, default=None, metavar="K",
                   help="grid points per integration (default: all, or split over the jobs)")
    p.add_argument("--psd-every", type=_positive_int, default=1, metavar="M",
                   help="keep S(omega, t) every M time steps (default 1)")
    p.add_argument("--resume", action="store_true",
                   help="keep the finished pem.nc or PEM chunks of the same run in --out")
    p.add_argument("--error-estimate", action="store_true",
                   help="also estimate each output's discretisation error (runs at dt/2 and on twice the "
                        "grid points: about 5 times the cost) into pem.nc")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a number > 0") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number > 0")
    return value


def _girder(text: str) -> list[int]:
    """One girder's deck nodes: ``A:B`` (the tags A to B) or ``A,B,C``."""
    try:
        if ":" in text:
            a, b = (int(t) for t in text.split(":"))
            nodes = list(range(a, b + 1))
        else:
            nodes = [int(t) for t in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: must be node tags A:B or A,B,C") from None
    if len(nodes) < 2:
        raise argparse.ArgumentTypeError(f"{text!r}: a girder needs at least 2 deck nodes")
    return nodes


def _span_bearings(text: str) -> tuple[float, float]:
    try:
        a, b = (float(t) for t in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: must be X1,X2, the x of a span's two bearings in m") from None
    return a, b


def _opensees_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("script", type=Path, metavar="SCRIPT.py", help="an OpenSeesPy script that builds the bridge")
    p.add_argument("--deck-nodes", type=_girder, nargs="+", default=None, metavar="A:B",
                   help="each girder's deck nodes in order along the track, A:B or A,B,C (default: the "
                        "script's DECK_NODES)")
    p.add_argument("--bearings", type=_span_bearings, nargs="+", default=None, metavar="X1,X2",
                   help="each span's two bearings, x in m (default: the script's BEARINGS)")
    p.add_argument("--modes", type=_positive_int, default=200, metavar="N", help="the lowest modes kept (default 200)")
    p.add_argument("--damping-ratio", type=float, default=0.01, metavar="ZETA",
                   help="every mode's damping ratio, or Rayleigh's with --rayleigh-frequencies (default 0.01)")
    p.add_argument("--rayleigh-frequencies", type=_positive_float, nargs=2, default=None, metavar=("F1", "F2"),
                   help="Rayleigh damping: the damping ratio at these two frequencies, Hz")


@command("bridge", "from-opensees", help="write the modal file DIR/bridge_modes.nc of an OpenSeesPy model",
         parents=(OUT_OPTIONS,), configure=_opensees_options)
def _bridge_from_opensees(args: argparse.Namespace) -> int:
    computing_module("reliability.commands").run_bridge_from_opensees(
        args.script, ensure_dir(args.out), n_modes=args.modes, damping_ratio=args.damping_ratio,
        rayleigh_frequencies=args.rayleigh_frequencies, deck_nodes=args.deck_nodes, bearings=args.bearings)
    return 0


def _irregularity_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--length", type=_positive_float, required=True, metavar="M",
                   help="track length of the sample, m")
    p.add_argument("--seed", type=_nonnegative_int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--sample", type=_nonnegative_int, default=0, metavar="K", help="sample index (default 0)")
    p.add_argument("--dx", type=_positive_float, default=None, metavar="DX",
                   help="spacing of the points, m (default: track.wavelength_min / 20)")


@command("irregularity", help="one harmonic-superposition irregularity sample (profile, alignment, cross-level)",
         parents=(CASE_OPTIONS, OUT_OPTIONS), configure=_irregularity_options)
def _irregularity(args: argparse.Namespace) -> int:
    case = _checked(_load(args.case, args.set))
    computing_module("reliability.commands").run_irregularity(
        case, ensure_dir(args.out), length=args.length, seed=args.seed, index=args.sample, dx=args.dx)
    return 0


def _prepare_run(args: argparse.Namespace):
    """The case (with ``--speed`` as an override), the commands module and the output folder."""
    sets = list(args.set or [])
    if getattr(args, "speed", None) is not None:
        sets.append(f"analysis.speed_kmh={args.speed!r}")
    case = _checked(_load(args.case, sets))
    return case, computing_module("reliability.commands"), ensure_dir(args.out)


def _mc_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--speed", type=float, metavar="KMH",
                   help="train speed in km/h (same as --set analysis.speed_kmh=KMH)")
    p.add_argument("--samples", type=_positive_int, required=True, metavar="N", help="number of samples")
    p.add_argument("--seed", type=_nonnegative_int, default=0, metavar="S", help="random seed (default 0)")
    _parallel_options(p, "parallel workers for batches of samples")
    p.add_argument("--batch", type=_positive_int, default=None, metavar="B",
                   help="samples per integration (rounded up to a multiple of 16)")
    p.add_argument("--resume", action="store_true", help="keep the finished batches in --out")
    p.add_argument("--offsets", action="store_true",
                   help="random frequency offsets within the grid cells (Shinozuka & Jan)")


@command("mc", help="Monte Carlo on harmonic-superposition samples (batches, parallel, resumable)",
         parents=(CASE_OPTIONS, OUT_OPTIONS), configure=_mc_options)
def _mc(args: argparse.Namespace) -> int:
    case, commands, out_dir = _prepare_run(args)
    commands.run_mc_command(case, out_dir, n_samples=args.samples, seed=args.seed, n_jobs=args.jobs,
                            batch_size=args.batch, resume=args.resume, backend=args.backend,
                            scheduler=args.scheduler, random_offsets=args.offsets)
    return 0


@command("pem", help="nonstationary PEM: mean, standard deviation and PSD of every output",
         parents=(CASE_OPTIONS, OUT_OPTIONS), configure=_pem_options)
def _pem(args: argparse.Namespace) -> int:
    case, commands, out_dir = _prepare_run(args)
    commands.run_pem_command(case, out_dir, n_jobs=args.jobs, chunk_size=args.chunk_size,
                             psd_every=args.psd_every, backend=args.backend, resume=args.resume,
                             error_estimate=args.error_estimate, scheduler=args.scheduler)
    return 0


def _report_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--speeds", type=_positive_float, nargs="+", default=None, metavar="KMH",
                   help="train speeds in km/h (default: the case's analysis.speed_kmh)")
    p.add_argument("--samples", type=_positive_int, default=100, metavar="N",
                   help="Monte Carlo samples per speed (default 100)")
    p.add_argument("--seed", type=_nonnegative_int, default=0, metavar="S", help="random seed (default 0)")
    _parallel_options(p, "parallel workers for PEM chunks and Monte Carlo batches")
    p.add_argument("--resume", action="store_true",
                   help="reuse the finished PEM runs and Monte Carlo batches in --out")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output directory (default reports/<case name>)")
    p.add_argument("--error-estimate", action="store_true",
                   help="also estimate each PEM output's discretisation error (runs at dt/2 and on twice the "
                        "grid points: about 5 times the PEM's cost)")
    p.add_argument("--sweep", nargs="+", default=None, metavar="KMH",
                   help="also run a PEM speed sweep (START:STOP:STEP or speeds) into DIR/sweep, linked from the page")


def _case_name(source: str) -> str:
    return Path(source).stem if source.endswith(".toml") else source


@command("report", help="PEM and Monte Carlo at several speeds: safety factors, Table 6, envelopes, HTML report",
         parents=(CASE_OPTIONS,), configure=_report_options)
def _report(args: argparse.Namespace) -> int:
    case = _load(args.case, args.set)
    sweep = _speed_list(args.sweep) if args.sweep else None
    _checked(case)
    name = _case_name(args.case)
    out_dir = ensure_dir(args.out if args.out is not None else Path("reports") / name)
    rep = computing_module("reliability.commands").run_report_command(
        case, out_dir, args.speeds or [case["analysis"]["speed_kmh"]], n_samples=args.samples, seed=args.seed,
        n_jobs=args.jobs, resume=args.resume, case_name=name, sweep_speeds=sweep,
        error_estimate=args.error_estimate, backend=args.backend, scheduler=args.scheduler)
    print(f"report: {out_dir / 'index.html'} ({rep.timings['total_s']:.1f} s)")
    return 0


def _sweep_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--speeds", nargs="+", required=True, metavar="KMH",
                   help="START:STOP:STEP in km/h (stop included), e.g. 200:400:10, or a list of speeds")
    _parallel_options(p, "speeds run in parallel")
    p.add_argument("--resume", action="store_true", help="keep the finished speeds in --out")


def _speed_list(items):
    if len(items) == 1 and ":" in items[0]:
        return parse_speeds(items[0])
    speeds = []
    for item in items:
        try:
            value = float(item)
        except ValueError:
            raise CaseError(f"--speeds {item!r}: must be a number in km/h or START:STOP:STEP") from None
        if not 0 < value < float("inf"):
            raise CaseError(f"--speeds {item!r}: must be a finite number > 0 (km/h)")
        speeds.append(value)
    return speeds


@command("sweep", help="PEM at many speeds: exceedance, first-passage probability and extreme values against speed",
         parents=(CASE_OPTIONS, OUT_OPTIONS), configure=_sweep_options)
def _sweep(args: argparse.Namespace) -> int:
    case = _load(args.case, args.set)
    speeds = _speed_list(args.speeds)
    _checked(case)
    out_dir = ensure_dir(args.out)
    computing_module("reliability.commands").run_sweep_command(
        case, out_dir, speeds, n_jobs=args.jobs, resume=args.resume, backend=args.backend, scheduler=args.scheduler)
    print(f"sweep: {out_dir / 'index.html'}")
    return 0


# --------------------------------------------------------------------------- parser and main


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of every registered command."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Random vibration of a train crossing a bridge by the pseudo-excitation method.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    groups = {(): parser.add_subparsers(dest="command_0", metavar="COMMAND", required=True)}
    for cmd in COMMANDS:
        for depth in range(1, len(cmd.path)):
            prefix = cmd.path[:depth]
            if prefix not in groups:
                group = groups[prefix[:-1]].add_parser(prefix[-1], help=GROUPS.get(prefix),
                                                       description=GROUPS.get(prefix))
                groups[prefix] = group.add_subparsers(dest=f"command_{depth}", metavar="COMMAND",
                                                      required=True)
        p = groups[cmd.path[:-1]].add_parser(cmd.path[-1], help=cmd.help, description=cmd.help,
                                             parents=list(cmd.parents))
        if cmd.configure is not None:
            cmd.configure(p)
        p.set_defaults(_run=cmd.run)
    return parser


def _error(message: str) -> None:
    print(f"{PROG}: error: {' '.join(str(message).split())}", file=sys.stderr)


def _os_message(exc: OSError) -> str:
    if exc.strerror and exc.filename is not None:
        return f"{exc.strerror}: {os.fsdecode(exc.filename)!r}"
    return str(exc) or type(exc).__name__


#: The library's parameter names -> this command line's options (:class:`pem.case.ParameterError`).
OPTION_OF = {"speeds_kmh": "--speeds", "n_samples": "--samples", "resume": "--resume", "backend": "--backend",
             "length": "--length", "dx": "--dx", "error_estimate": "--error-estimate"}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``pemvbi`` command line; return the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors (status 2)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    try:
        status = args._run(args)
    except ParameterError as exc:  # a library function's argument, named as this command's option
        _error(exc.for_options(OPTION_OF))
        return 2
    except CaseError as exc:
        _error(str(exc))
        return 2
    except BrokenPipeError:  # e.g. `pemvbi case show | head`
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 0
    except OSError as exc:
        _error(_os_message(exc))
        return 2
    except KeyboardInterrupt:
        _error("interrupted")
        return 130
    return int(status or 0)


if __name__ == "__main__":
    sys.exit(main())
