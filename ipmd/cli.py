"""The ``ipmd`` command line (also ``python -m ipmd``).

    ipmd bound --N 6 --tau 6 --gamma 0.99 --k 600 [--gap0 G --D0 D] [--r-min -1 --r-max 1] [--order cyclic]
    ipmd run --tasks thesis --order cyclic --step theorem --iterations 600 --out run.csv
    ipmd run --tasks maze:side=1000,tasks=6,seed=1 --iterations 5
    ipmd sweep SPEC.toml --out DIR [--jobs N] [--scheduler ADDRESS] [--quiet | --progress]
    ipmd figures [--fast] [--force] [--output DIR] [--notebooks DIR] [--quiet | --progress]
    ipmd cite [--format bibtex|cff] [--cff CITATION.cff]

Mistakes in the arguments print one line and exit with status 2. A bare ``ipmd`` (no command)
prints the usage and the list of commands on stderr and exits with status 2 too: nothing was
asked for, so a script that calls it should not read success (git exits 1 there, its generic
failure; 2 is this command line's status for a usage mistake, and argparse's).

Every command runs from a wheel installed with the core dependencies only, or refuses in one
line naming the extra to install (status 2) before it writes anything: ``ipmd figures`` needs
``ipmd[notebooks]``, ``ipmd sweep --scheduler`` needs ``ipmd[dask]``, a sweep or run on UMFPACK
or PARDISO needs ``ipmd[umfpack]`` or ``ipmd[pardiso]``, and ``ipmd cite --cff FILE`` needs
PyYAML (``ipmd cite`` itself prints the citation the package carries).

Progress bars (``ipmd sweep``, ``ipmd figures``) go to stderr when it is a terminal, and not into
a log file; ``--progress`` shows them anyway, ``--quiet`` never.
"""

from __future__ import annotations

import sys

TYPE_CHECKING = False  # typing itself is not imported: the command line starts before any heavy import
if TYPE_CHECKING:
    import argparse
    from collections.abc import Iterable, Sequence
    from types import FrameType
    from typing import Any, NoReturn

    from .problems.mdp import MultiTaskMDP
    from .schedules.steps import StepSize

__all__ = ["main"]

#: ``--solver``'s choices: :data:`ipmd.linsolve.SOLVERS` (not imported here, to keep the start quick).
LINEAR_SOLVERS = ("auto", "superlu", "gmres", "umfpack", "pardiso", "bicgstab")


class UsageError(Exception):
    """A bad argument: reported in one line, exit status 2."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C's KeyboardInterrupt, so that whatever
    cleans up after an interrupt (a sweep stopping its workers) does so on either signal."""


#: Seconds after a signal's interrupt was raised in the main thread before it is raised again,
#: while the main thread is not handling an exception and main() has not returned: C code that
#: calls back into Python (a compiled module's initialisation) may clear the exception and carry
#: on, and the command would then run to its end (issue 29: SIGTERM 0.28 s into
#: ``ipmd run --iterations 100000000`` at a load of 5, and the run went on past 60 s). An
#: interrupt being handled (a sweep stopping its workers) is never interrupted again.
REDELIVER_AFTER = 5.0


class _Signals:
    """The handlers of SIGTERM and SIGINT while main() runs: each raises its interrupt
    (:class:`Terminated`, KeyboardInterrupt) in the main thread, and a watchdog thread raises it
    again every :data:`REDELIVER_AFTER` seconds if it was swallowed."""

    def __init__(self) -> None:
        import threading

        self.received: int | None = None
        self.done = threading.Event()
        self.watchdog: threading.Thread | None = None

    def handler(self, signum: int, frame: FrameType | None) -> NoReturn:
        import signal
        import threading

        self.received = signum
        if self.watchdog is None:
            self.watchdog = threading.Thread(target=self._watch, name="ipmd-signal-watchdog", daemon=True)
            self.watchdog.start()
        raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()

    def _watch(self) -> None:
        import os
        import threading

        main = threading.main_thread().ident
        while not self.done.wait(REDELIVER_AFTER):
            handled = sys._current_exceptions().get(main) if main is not None else None
            value = handled[1] if isinstance(handled, tuple) else handled  # a tuple before Python 3.12
            if value is None and self.received is not None:  # not handling it, nor anything: swallowed
                os.kill(os.getpid(), self.received)


def _parser_class() -> type[argparse.ArgumentParser]:
    import argparse  # here, not at the top: main() installs its signal handler before any import

    class DefaultsFormatter(argparse.HelpFormatter):
        """Appends "(default: …)" to an option's help, as argparse.ArgumentDefaultsHelpFormatter
        does, except where there is nothing to show: no default (None; such options say in their
        own words what leaving them out does), an on/off flag, or a help text that already
        names its default."""

        def _get_help_string(self, action: argparse.Action) -> str:
            text = action.help or ""
            if "%(default)" in text or not action.option_strings or action.default in (None, argparse.SUPPRESS):
                return text
            if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
                return text
            return text + " (default: %(default)s)"

    class Parser(argparse.ArgumentParser):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            kwargs.setdefault("formatter_class", DefaultsFormatter)
            super().__init__(*args, **kwargs)

        def error(self, message: str) -> NoReturn:  # argparse would print the usage too; one line is the contract
            raise UsageError(f"{self.prog}: {message}")

    return Parser


#: What each optional part of the command line needs: (the extra, what the extra's install
#: provides, checked by module name without importing it).
EXTRAS = {
    "notebooks": ("ipmd[notebooks]", ("jupytext", "nbclient", "nbformat", "ipykernel")),
    "dask": ("ipmd[dask]", ("dask", "distributed")),
}


def _require_extra(command: str, extra: str, what: str) -> None:
    """Refuse, in one line naming the extra, a command whose optional dependencies are missing:
    checked before anything is written (``importlib.util.find_spec``, nothing imported)."""
    import importlib.util

    install, modules = EXTRAS[extra]
    missing = [module for module in modules if importlib.util.find_spec(module) is None]
    if missing:
        raise UsageError(f"ipmd {command}: {what} needs the {extra} extra ({', '.join(missing)} not installed): "
                         f"pip install '{install}'")


def _progress(args: argparse.Namespace) -> bool | None:
    """``--progress``: True (a bar even when stderr is not a terminal); ``--quiet``: False;
    neither: None, a bar only when stderr is a terminal (tqdm's ``disable=None``)."""
    if args.progress:
        return True
    return False if args.quiet else None


def _problem_and_step(args: argparse.Namespace) -> tuple[MultiTaskMDP, StepSize]:
    """The problem of ``--tasks`` and the schedule of ``--step`` (:mod:`ipmd.problems.specs`)."""
    from .problems.specs import SpecError, parse_step, parse_task_spec

    try:
        spec = parse_task_spec(args.tasks)
    except SpecError as error:
        raise UsageError(f"ipmd run: --{error}") from None
    mdp = spec.build(args.gamma)
    try:
        return mdp, parse_step(args.step, mdp.n_tasks, args.tau)
    except SpecError as error:
        raise UsageError(f"ipmd run: --{error}") from None


def _check_flags(command: str, args: argparse.Namespace, **flags: Any) -> None:
    """Refuse bad values with the flag's name: ``flags`` maps a flag to (value, test, wanted)."""
    import math

    for flag, (value, test, wanted) in flags.items():
        if value is None:
            continue
        if isinstance(value, float) and not math.isfinite(value) or not test(value):
            raise UsageError(f"ipmd {command}: --{flag} must be {wanted}, got {value}")


def _bound(args: argparse.Namespace) -> int:
    from .theory import bounds
    _check_flags("bound", args,
                 N=(args.N, lambda v: 1 <= v <= 2**53, "an integer in [1, 2**53]"),
                 tau=(args.tau, lambda v: args.N <= v <= 2**53, f"an integer >= --N = {args.N}"),
                 gamma=(args.gamma, lambda v: 0 < v < 1, "in the open interval (0, 1)"),
                 gap0=(args.gap0, lambda v: v >= 0, "finite and >= 0"),
                 D0=(args.D0, lambda v: v >= 0, "finite and >= 0"),
                 **{"r-min": (args.r_min, lambda v: True, "finite"), "r-max": (args.r_max, lambda v: True, "finite")})

    if not args.r_max > args.r_min:
        raise UsageError(f"ipmd bound: --r-max must be > --r-min, got {args.r_max:g} and {args.r_min:g}")
    if args.k < 1:
        raise UsageError(f"ipmd bound: --k must be >= 1, got {args.k}")
    lines = [f"Theorem 3.6 at N = {args.N}, τ = {args.tau}, γ = {args.gamma}, k = {args.k}, "
             f"gap0 = {args.gap0}, D0 = {args.D0}, rewards in [{args.r_min:g}, {args.r_max:g}]"]
    labels = {"theorem_3_6": "Eq. (3.2) as printed", "proof_final": "proof's last display",
              "corrected": "corrected (audit)", "repaired": "repaired (best iterate)"}
    for name, form in bounds.FORMS.items():
        label = f"  {labels[name]:<26}: "
        if args.k < form.min_k:
            lines.append(label + f"undefined at k = {args.k} (divides by zero)   [{form.status}]")
            continue
        if name == "repaired":
            try:
                bounds.check_block_order(args.N, args.tau, args.order)
            except ValueError as error:
                lines.append(label + f"not covered: {error}")
                continue
        value = bounds.evaluate_form(name, args.N, args.tau, args.gamma, args.k, args.gap0, args.D0,
                                     r_min=args.r_min, r_max=args.r_max, order=args.order)
        lines.append(label + f"{value:.10g}   [{form.status}] {form.verdict}")
    trivial = bounds.trivial_bound(args.N, args.gamma, args.r_max, args.r_min)
    lines.append(f"  {'trivial NΔR/(1−γ)':<26}: {trivial:.10g}")
    lines.append("  only 'proven' forms are bounds; derivation and verdicts: docs/theorem_3_6.md")
    print("\n".join(lines))
    return 0


def _run(args: argparse.Namespace) -> int:
    from ._core.io import atomic_path, check_output_file
    from .evaluation.exact import optimal_objective
    from .solvers.methods import ipmd, pmd

    _check_flags("run", args,
                 gamma=(args.gamma, lambda v: 0 < v < 1, "in the open interval (0, 1)"),
                 tau=(args.tau, lambda v: v >= 1, "a positive integer"),
                 tol=(args.tol, lambda v: v > 0, "finite and > 0"))
    if args.out:
        check_output_file(args.out, "--out")  # before any work is done
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"ipmd run: --seed must be a non-negative integer, got {args.seed}")
    if args.order in ("bounded", "block") and args.tau is None:
        raise UsageError(f"ipmd run: --order {args.order} needs --tau, "
                         + ("the window of Assumption 1" if args.order == "bounded" else "the block length"))
    if args.iterations < 1:
        raise UsageError(f"ipmd run: --iterations must be >= 1, got {args.iterations}")
    if args.tsallis_index is not None and args.mirror != "tsallis":
        raise UsageError(f"ipmd run: --tsallis-index needs --mirror tsallis, got --mirror {args.mirror}")
    _check_flags("run", args, **{"tsallis-index": (args.tsallis_index, lambda v: 0 < v <= 2 and v != 1,
                                                   "in (0, 1) or (1, 2] (1 is the KL step, --mirror exact)")})
    mdp, step = _problem_and_step(args)
    if args.method == "pmd":
        run = pmd(mdp, args.iterations, step, mirror=args.mirror, progress=args.progress, solver=args.solver,
                  tsallis_index=args.tsallis_index, tol=args.tol)
    else:
        order = args.order
        if "," in order:
            try:
                order = [int(task) for task in order.split(",")]
            except ValueError:
                raise UsageError(f"ipmd run: --order must be a name or comma-separated task indices, "
                                 f"got {args.order!r}") from None
        run = ipmd(mdp, args.iterations, step, order=order, seed=args.seed, mirror=args.mirror,
                        progress=args.progress, tau=args.tau if args.order in ("bounded", "block") else None,
                        solver=args.solver, tsallis_index=args.tsallis_index, tol=args.tol)
    optimum = None if args.no_optimum else optimal_objective(mdp, solver=args.solver)
    frame = run.to_frame(optimum=optimum)
    if args.out:
        with atomic_path(args.out) as temporary:  # a failed write leaves the old file intact
            frame.to_csv(temporary, index=False, float_format="%.12g")
    against = "" if optimum is None else f"f(π*) = {optimum:.6f}, error {optimum - run.objective[-1]:.3e}, "
    print(f"{run.method}: f(π_0) = {run.objective0:.6f}, f(π_{run.iterations}) = {run.objective[-1]:.6f}, "
          f"{against}{_realised_tau_text(run.tau, run.tasks, mdp.n_tasks)}, {run.wall_time:.3f} s, "
          f"solver {run.settings['solver']}" + _certificate_text(run, args.tol, args.iterations)
          + (f"; wrote {args.out}" if args.out else ""))
    return 0


def _certificate_text(run: Any, tol: float | None, iterations: int) -> str:
    """What the summary line of ``ipmd run --tol`` says: the last iterate's reach certificate
    (``Run.certificate``) and where the run stopped, or that no iterate reached ``tol``."""
    if tol is None:
        return ""
    last = float(run.certificate[-1])
    if last <= tol:
        return (f"; certificate C(π_{run.iterations}) = {last:.3e} <= --tol {tol:g}: stopped at k = "
                f"{run.iterations} of {iterations}")
    return f"; certificate C(π_{run.iterations}) = {last:.3e} > --tol {tol:g}: not reached in {iterations} iterations"


def _realised_tau_text(tau: int, tasks: Iterable[int], n_tasks: int) -> str:
    """What the summary line of ``ipmd run`` says about ``Run.tau``: the τ this run's task order
    *realised*, not the τ given to ``--tau`` or assumed by ``--step theorem``.

    It is the smallest τ for which the drawn order meets Assumption 1 (every task drawn at least
    once in every window [k − τ, k)) over the run's K updates, as
    :func:`ipmd.schedules.orders.realised_tau` computes it: one more than the longest stretch of
    consecutive updates that miss some task, counting the run's start and end, so a task never
    drawn gives K + 1. Centralised PMD (``tasks`` all −1) uses every task at every update: τ = 1.
    """
    tasks = [int(task) for task in tasks]
    if all(task < 0 for task in tasks):
        return f"realised τ = {tau} (centralised: every task's Q at every update)"
    text = (f"realised τ = {tau} (the smallest τ of Assumption 1 that this task order meets: "
            f"no task missed for more than {tau - 1} update{'s' if tau != 2 else ''} in a row")
    never = n_tasks - len(set(tasks))
    if never:
        text += f"; {never} of {n_tasks} tasks never drawn in {len(tasks)} update{'s' if len(tasks) != 1 else ''}"
    return text + ")"


def _sweep(args: argparse.Namespace) -> int:
    if args.scheduler is not None:
        _require_extra("sweep", "dask", "--scheduler (a Dask cluster)")
    from .evaluation.linsolve import requested_solver
    from .experiments.sweeps import load_spec, sweep

    spec = load_spec(args.spec)  # refuses a bad spec by its key, before anything is written
    solvers = spec["solver"].get("solver", "auto")
    for solver in solvers if isinstance(solvers, list) else [solvers]:
        try:  # UMFPACK and PARDISO are extras: refused here, not in every run after the directory is made
            requested_solver(solver)
        except ValueError as error:  # "auto" fails only through IPMD_SPARSE_SOLVER, which the message names
            where = "" if str(solver).lower() == "auto" else "spec solver.solver: "
            raise UsageError(f"ipmd sweep: {where}{_one_line(error)}") from None
    try:
        results = sweep(args.spec, args.out, jobs=args.jobs, scheduler=args.scheduler, progress=_progress(args))
    except RuntimeError as error:  # some runs failed (recorded in runs.parquet), or a worker died
        print(f"ipmd sweep: {_one_line(error)}", file=sys.stderr)
        return 1
    except ImportError as error:  # --scheduler without dask: the message says what to install
        print(f"ipmd sweep: {_one_line(error)}", file=sys.stderr)
        return 2
    print(f"ipmd sweep: {results['run'].nunique() if len(results) else 0} runs, {len(results)} rows in "
          f"{args.out}/results.parquet")
    return 0


def _figures(args: argparse.Namespace) -> int:
    from pathlib import Path

    _require_extra("figures", "notebooks", "executing the notebooks")  # before anything is imported or written
    from ._core.io import check_output_dir
    from ._core.paths import paper_figures, require_repository_root, scratch
    from .experiments import notebooks as runner

    # Defaults come from the repository root, whatever the working directory; a fast build never
    # writes into the committed paper_figures/ unless --output names it.
    sources = Path(args.notebooks) if args.notebooks else require_repository_root("--notebooks") / "notebooks"
    if args.against is not None and not args.check:
        raise ValueError("--against needs --check")
    if args.check and args.fast:
        raise ValueError("--check compares the full setting with the committed figures: leave out --fast")
    if args.output:
        output = Path(args.output)
    else:
        output = scratch("figures-check") if args.check else runner.default_output(args.fast)
    runner.notebook_paths(sources)  # refuses a missing or empty notebooks directory, before any output
    against = None
    if args.check:
        from .experiments.comparison import load_tolerances

        against = Path(args.against) if args.against else paper_figures()
        if not against.is_dir():
            raise ValueError(f"--against {str(against)!r} is not a directory")
        if output.resolve() == against.resolve():
            raise ValueError("--check builds into --output and compares it with --against: they must differ")
        tolerances = load_tolerances(sources / "tolerances.toml")
    check_output_dir(output, "--output")
    print(f"ipmd figures: {sources} -> {output}{' (fast setting)' if args.fast else ''}", flush=True)
    runner.build(sources, output, fast=args.fast, force=args.force, progress=_progress(args))
    if against is None:
        return 0
    from ._core.io import atomic_path
    from .experiments.comparison import compare_figures, summarise

    report = compare_figures(output, against, tolerances)
    destination = output.with_name(output.name + ".report.csv")
    with atomic_path(destination) as temporary:
        report.to_csv(temporary, index=False)
    lines = summarise(report)
    print("\n".join(lines))
    failed = sum(line.startswith("EXCEEDS") for line in lines)
    print(f"ipmd figures --check: {output} against {against}: "
          + (f"{failed} table(s) beyond their tolerance" if failed else "every table within its tolerance")
          + f"; the whole report in {destination}")
    return 1 if failed else 0


def _cite(args: argparse.Namespace) -> int:
    import importlib.util
    from pathlib import Path

    from ._core.citation import PACKAGED_BIBTEX, PACKAGED_CFF, bibtex, load_cff

    if not args.cff:  # the package's copies of CITATION.cff and its BibTeX: no YAML parser needed
        print((PACKAGED_CFF if args.format == "cff" else PACKAGED_BIBTEX).read_text(encoding="utf-8"), end="")
        return 0
    if importlib.util.find_spec("yaml") is None:
        raise UsageError("ipmd cite: --cff needs PyYAML to read a CITATION.cff: pip install pyyaml "
                         "(without --cff, ipmd cite prints the citation the package carries)")
    path = Path(args.cff)
    cff = load_cff(path)  # refuses a file that is not a CITATION.cff, or a malformed field, in either format
    print(path.read_text(encoding="utf-8") if args.format == "cff" else bibtex(cff, source=f"--cff {str(path)!r}"),
          end="")
    return 0


def _parser() -> argparse.ArgumentParser:
    Parser = _parser_class()
    from ._core.version import __version__

    parser = Parser(prog="ipmd", description="Incremental Policy Mirror Descent (IPMD) for multi-task RL.",
                    epilog="`ipmd COMMAND --help` gives each command's options.")
    parser.add_argument("--version", action="version", version=f"ipmd {__version__}")
    sub = parser.add_subparsers(dest="command", title="commands", metavar="COMMAND", parser_class=Parser)

    bound = sub.add_parser("bound", help="evaluate the bound of Theorem 3.6",
                           description="Evaluate every form of Theorem 3.6 with its verdict: Eq. (3.2), the proof's "
                                       "last display, the corrected chain and the repaired (proven) bound.")
    bound.add_argument("--N", type=int, required=True, help="number of tasks (required)")
    bound.add_argument("--tau", type=int, required=True, help="τ of Assumption 1, ≥ N (required)")
    bound.add_argument("--gamma", type=float, required=True, help="discount factor in (0, 1) (required)")
    bound.add_argument("--k", type=int, required=True, help="iteration count, ≥ 1 (required)")
    bound.add_argument("--gap0", type=float, default=0.0, help="the initial gap f(π*) − f(π0)")
    bound.add_argument("--D0", type=float, default=0.0, help="the initial divergence E_ρ*[D_π0^π*] from π*")
    bound.add_argument("--r-min", type=float, default=0.0, help="smallest reward, for the trivial bound")
    bound.add_argument("--r-max", type=float, default=1.0, help="largest reward")
    bound.add_argument("--order", default="cyclic", choices=("cyclic", "shuffled", "block", "random", "bounded"),
                       help="the task order, for the repaired bound (proven for cyclic, shuffled, block)")
    bound.set_defaults(handler=_bound)

    run = sub.add_parser("run", help="run a solver and write the tidy per-iteration table",
                         description="Run IPMD (Algorithm 3.1) or centralised PMD on a problem.")
    run.add_argument("--tasks", default="thesis",
                     help="thesis, thesis-continuing (either with :n=K for the first K mazes), union, "
                          "maze:side=S,tasks=N[,density=D,seed=K,slip=P,continuing=1,rho=uniform] "
                          "or garnet:states=S,actions=A,branching=B,tasks=N[,seed=K]")
    run.add_argument("--gamma", type=float, default=0.99, help="discount factor in (0, 1)")
    run.add_argument("--method", choices=("ipmd", "pmd"), default="ipmd",
                     help="ipmd (Algorithm 3.1, one task's Q per iteration) or pmd (centralised, Algorithm 2.1 on "
                          "the summed Q)")
    run.add_argument("--order", default="cyclic", help="cyclic, random, shuffled, bounded, block or e.g. 0,1,2,…")
    run.add_argument("--step", default="theorem",
                     help="theorem (Theorem 3.6's 2/√(k+τ+1)), thesis[:M] (1/√(⌊k/M⌋+1), M = N by default), "
                          "constant:ALPHA or geometric:ALPHA0,RATIO")
    run.add_argument("--iterations", type=int, default=600, help="number of updates K")
    run.add_argument("--tau", type=int, default=None,
                     help="τ: required with --order bounded (the window) or block (the block length, a multiple of N); "
                          "used by --step theorem (default: N)")
    run.add_argument("--seed", type=int, default=None,
                     help="seed of the task order's random draws (random, shuffled, bounded, block), a non-negative "
                          "integer (default: none, fresh entropy from the operating system, so a random order is not "
                          "repeatable; the table's task column still records the order drawn)")
    run.add_argument("--mirror", choices=("exact", "slsqp", "tsallis"), default="exact",
                     help="exact: the closed-form KL step; slsqp: Appendix A's SLSQP solve per state, to reproduce "
                          "the thesis' own numbers (slow); tsallis: the Tsallis divergence of index --tsallis-index "
                          "in place of KL (beyond the thesis)")
    run.add_argument("--tsallis-index", type=float, default=None,
                     help="the Tsallis index q of --mirror tsallis, in (0, 1) or (1, 2]; q -> 1 is the KL step "
                          "(default: 0.5 with --mirror tsallis; refused with the other mirrors)")
    run.add_argument("--solver", choices=LINEAR_SOLVERS, default="auto",
                     help="the linear solver of the exact evaluations in the sparse layout: auto (chosen per problem), "
                          "superlu, gmres, umfpack (ipmd[umfpack]), pardiso (ipmd[pardiso]) or bicgstab "
                          "(Jacobi-preconditioned, certified residual, direct fallback)")
    run.add_argument("--tol", type=float, default=None,
                     help="stop at the first iterate whose reach certificate C(π) is <= TOL, a proven "
                          "f(π*) − f(π) <= TOL that needs no f(π*) (docs/theory.md); --iterations is then a maximum "
                          "and the table gains a certificate column (default: none, run all --iterations)")
    run.add_argument("--out", default=None,
                     help="CSV file for the per-iteration table (default: none, only the summary line is printed)")
    run.add_argument("--progress", action="store_true", help="show a progress bar")
    run.add_argument("--no-optimum", action="store_true",
                     help="skip computing f(π*) (policy iteration) and the error column: for very large problems")
    run.set_defaults(handler=_run)

    swp = sub.add_parser("sweep", help="run a sweep spec (TOML) on joblib or Dask, resumable",
                         description="Run every setting × seed of a sweep spec; finished runs are kept in --out.")
    swp.add_argument("spec", help="the sweep spec, a TOML file")
    swp.add_argument("--out", required=True, help="the sweep's directory (required)")
    swp.add_argument("--jobs", type=int, default=1, help="worker processes on this machine (-1: every core)")
    swp.add_argument("--scheduler", default=None,
                     help="a Dask scheduler address tcp://host:port, or 'local' for a local Dask cluster "
                          "(default: none, joblib with --jobs workers)")
    _progress_flags(swp)
    swp.set_defaults(handler=_sweep)

    figs = sub.add_parser("figures", help="regenerate the thesis' figures (what `make figures` does)",
                          description="Execute the notebooks into paper_figures/, re-running only what changed.")
    figs.add_argument("--notebooks", default=None,
                      help="the notebooks' directory (default: notebooks/ of the repository)")
    figs.add_argument("--output", default=None,
                      help="where figures, tables, stamps and provenance.json go (default: paper_figures/ of the "
                           "repository; with --fast, build/figures-fast/)")
    figs.add_argument("--fast", action="store_true", help="the small setting used by the tests")
    figs.add_argument("--force", action="store_true", help="re-execute every notebook")
    _progress_flags(figs)
    figs.add_argument("--check", action="store_true",
                      help="build into build/figures-check/ (or --output) and compare every table with the committed "
                           "paper_figures/ within the tolerances of notebooks/tolerances.toml; exit 1 if one exceeds")
    figs.add_argument("--against", default=None,
                      help="with --check: the figures to compare with (default: paper_figures/ of the repository)")
    figs.set_defaults(handler=_figures)

    cite = sub.add_parser("cite", help="print how to cite the thesis and this software (BibTeX or CITATION.cff)",
                          description="BibTeX entries generated from CITATION.cff, with real keys: the thesis "
                                      "(the preferred citation), the software and the thesis' paper.")
    cite.add_argument("--format", choices=("bibtex", "cff"), default="bibtex",
                      help="bibtex: the entries, keys such as bai2024sample and ipmd2026; cff: the file itself")
    cite.add_argument("--cff", default=None,
                      help="a CITATION.cff to read, with PyYAML (default: the package's copy of the repository's "
                           "CITATION.cff)")
    cite.set_defaults(handler=_cite)
    return parser


def _progress_flags(command: argparse.ArgumentParser) -> None:
    """``--quiet`` and ``--progress``, one or neither (neither: a bar only on a terminal)."""
    group = command.add_mutually_exclusive_group()
    group.add_argument("--quiet", action="store_true", help="no progress bar")
    group.add_argument("--progress", action="store_true",
                       help="a progress bar even when stderr is not a terminal (without either flag, only on one)")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status: 0, 1 when runs of a sweep failed, 2 for a
    bad argument, 130 after Ctrl-C (SIGINT) and 143 after SIGTERM, each reported in one line."""
    import signal
    import threading

    main_thread = threading.current_thread() is threading.main_thread()  # where signal handlers can be set
    signals = _Signals()
    previous = {}
    if main_thread:
        previous[signal.SIGTERM] = signal.signal(signal.SIGTERM, signals.handler)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not where SIGINT is ignored
            previous[signal.SIGINT] = signal.signal(signal.SIGINT, signals.handler)
    try:
        parser = _parser()
        args = parser.parse_args(argv)
        if args.command is None:  # a bare `ipmd`: the usage and the commands, not one line
            print(parser.format_help(), end="", file=sys.stderr)
            return 2
        return args.handler(args)
    except (ImportError, SystemError) as error:
        # A signal during a compiled module's initialisation (scipy's, numpy's) comes out as
        # "ImportError: initialization failed" (or a SystemError) caused by the interrupt.
        # Some lose the interrupt on the way ("PyCapsule_Import could not import module
        # "datetime"", numpy's, under a SIGINT at a load of 4: no KeyboardInterrupt behind it),
        # so an import that fails after a signal arrived is that signal's doing too.
        interrupt = _interrupt_behind(error)
        if interrupt is None and signals.received is None:
            raise
        terminated = isinstance(interrupt, Terminated) if interrupt is not None else signals.received == signal.SIGTERM
        print("ipmd: terminated" if terminated else "ipmd: interrupted", file=sys.stderr)
        return 143 if terminated else 130
    except UsageError as error:
        print(error, file=sys.stderr)
        return 2
    except (ValueError, TypeError, OverflowError) as error:
        print(f"ipmd: error: {_one_line(error)}", file=sys.stderr)
        return 2
    except MemoryError:
        print("ipmd: error: out of memory (try fewer iterations or a smaller budget)", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"ipmd: error: {_one_line(error)}", file=sys.stderr)
        return 2
    except Terminated:
        print("ipmd: terminated", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("ipmd: interrupted", file=sys.stderr)
        return 130
    finally:
        signals.done.set()
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _interrupt_behind(error: BaseException) -> KeyboardInterrupt | None:
    """The KeyboardInterrupt (or :class:`Terminated`) that ``error`` was raised from, if any."""
    seen: set[int] = set()
    cause: BaseException | None = error
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return cause
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return None


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split()) or type(error).__name__


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
