"""Execute the notebooks that regenerate the thesis' figures (``make figures``, ``ipmd figures``).

The notebooks are jupytext percent scripts (``notebooks/*.py``). Each is executed headless with
nbclient on the ``python3`` kernel of this environment, which talks to it over IPC sockets in a
private temporary directory (not TCP); a failing assertion in any cell fails the build. A
notebook is re-executed only when it, the package or the environment (package versions, BLAS,
Python) changed since its last successful run, unless ``force``: a stamp in ``<output>/.stamps``
records the SHA-256 of all that and of every file the notebook wrote, so a notebook whose
outputs were deleted or altered is executed again. ``<output>/provenance.json`` records the
environment and the git revision behind the outputs. Outputs, stamps and the provenance are
written atomically.

Default paths come from the repository root (:mod:`ipmd._core.paths`): the notebooks are
``<root>/notebooks``; a full build writes into ``<root>/paper_figures``, the committed artifact,
and a fast one into ``<root>/build/figures-fast``, so that only an explicit ``output_dir``
puts fast results into ``paper_figures``.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path
from typing import Any

from .._core.io import atomic_write_text, check_output_dir, sha256
from .._core.paths import paper_figures, repository_root, require_repository_root, scratch, source_digest
from .._core.types import PathLike
from .._core.validate import progress_disable

__all__ = ["notebook_paths", "default_output", "execute_notebook", "build", "environment", "provenance",
           "pinned_kernels", "PINNED_KERNELS", "PROVENANCE"]

#: The provenance file a build writes into its output directory.
PROVENANCE = "provenance.json"
#: Packages whose versions the provenance records besides ipmd's own dependencies.
RUNNER_PACKAGES = ("ipmd", "jupytext", "nbclient", "nbformat", "ipykernel", "jupyter_client", "pyzmq")


def default_output(fast: bool) -> Path:
    """Where ``build`` writes unless told: ``<root>/paper_figures`` for the full setting,
    ``<root>/build/figures-fast`` for the fast one (never the committed artifact)."""
    return scratch("figures-fast") if fast else paper_figures()


def notebook_paths(notebooks_dir: Path) -> list[Path]:
    """The notebooks of ``notebooks_dir``: every ``*.py`` not starting with ``_``, sorted.
    Refuses a directory that does not exist or holds no notebook."""
    notebooks_dir = Path(notebooks_dir)
    if not notebooks_dir.is_dir():
        raise ValueError(f"notebooks directory {str(notebooks_dir)!r} does not exist")
    notebooks = sorted(p for p in notebooks_dir.glob("*.py") if not p.name.startswith("_"))
    if not notebooks:
        raise ValueError(f"notebooks directory {str(notebooks_dir)!r} holds no notebook (*.py)")
    return notebooks


def _sweep_inputs(notebook: Path) -> list[Path]:
    """The sweep specs a notebook names (as a quoted string: ``"orders"`` for
    ``sweeps/orders.toml``) and their committed tables (``sweeps/<name>/``, without ``runs/``)."""
    text = notebook.read_text()
    inputs = []
    for spec in sorted((notebook.parent / "sweeps").glob("*.toml")):
        if f'"{spec.stem}"' in text:
            tables = spec.with_suffix("")
            inputs += [spec] + sorted(p for p in tables.glob("*") if p.is_file())
    return inputs


#: The CPU kernels a figures build pins on x86-64 machines with AVX2 and FMA (docs/figures.md):
#: OpenBLAS's Haswell kernels, which OpenBLAS picks by itself on AMD Zen and Intel Haswell to
#: Broadwell but not on Intel's AVX-512 machines (SkylakeX, Cooper Lake, Sapphire Rapids), where
#: the thesis' SLSQP line moved by up to 0.017 in f and the exact lines in their last bits; numpy's
#: own loops without their AVX-512 variants (its dispatch groups X86_V4, AVX512_ICL, AVX512_SPR);
#: and one BLAS thread, since a threaded reduction's sum depends on the number of threads.
PINNED_KERNELS = {"OPENBLAS_CORETYPE": "Haswell", "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
                  "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


def _has_avx2_fma() -> bool:
    """Whether this CPU runs OpenBLAS's Haswell kernels (AVX2 and FMA3), as numpy detects it."""
    import importlib

    try:
        features = importlib.import_module("numpy._core._multiarray_umath").__cpu_features__
    except (ImportError, AttributeError):  # pragma: no cover - a numpy without the runtime feature table
        return False
    return bool(features.get("AVX2") and features.get("FMA3"))


def pinned_kernels(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment variables that pin the CPU kernels of a figures build: ``PINNED_KERNELS``
    on an x86-64 machine with AVX2 and FMA3, none elsewhere (another architecture, or an x86-64
    without AVX2, computes with its own kernels; ``make check-figures`` compares within
    tolerances there). A variable already set in ``environ`` (``os.environ`` by default) is left
    as the caller set it, so ``OPENBLAS_CORETYPE=Sandybridge make check-figures`` builds with
    another kernel on purpose."""
    environ = os.environ if environ is None else environ
    if platform.machine().lower() not in ("x86_64", "amd64") or not _has_avx2_fma():
        return {}
    return {key: value for key, value in PINNED_KERNELS.items() if key not in environ}


#: Run in a fresh interpreter with a build's environment: what the kernels will load.
_KERNEL_PROBE = "import json; from ipmd._core.floating import loaded_kernels; print(json.dumps(loaded_kernels()))"


def _kernels(variables: dict[str, str]) -> dict:
    """The BLAS libraries (threadpoolctl: library, version, threading layer, CPU kernel,
    threads) and numpy's SIMD dispatch groups that an interpreter started with ``variables``
    loads, measured in one, since this process' own may already be loaded differently."""
    import sys

    completed = subprocess.run([sys.executable, "-c", _KERNEL_PROBE], capture_output=True, text=True, timeout=120,
                               env={**os.environ, **variables})
    if completed.returncode:
        raise RuntimeError(f"could not read the BLAS and SIMD kernels of the notebooks' interpreter: "
                           f"{completed.stderr.strip().splitlines()[-1:] or completed.returncode}")
    return json.loads(completed.stdout)


def environment() -> dict:
    """What the figures depend on besides the sources: Python, the platform, the versions of
    ipmd's dependencies and of the notebook runner, the kernel variables a build pins
    (:func:`pinned_kernels`, or those the caller set), and the BLAS and numpy SIMD kernels that
    the notebooks' interpreter then loads."""
    from packaging.requirements import Requirement

    requirements = [Requirement(text) for text in metadata.requires("ipmd") or []]
    names = {requirement.name for requirement in requirements
             if requirement.marker is None or "extra" not in str(requirement.marker)}
    packages: dict[str, str | None] = {}
    for name in sorted(names | set(RUNNER_PACKAGES), key=str.lower):
        try:
            packages[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            packages[name] = None
    pinned = pinned_kernels()
    kernels = _kernels(pinned)
    variables = {key: os.environ.get(key, pinned.get(key)) for key in PINNED_KERNELS}
    return {"python": {"version": platform.python_version(), "implementation": platform.python_implementation()},
            "platform": {"system": platform.system(), "machine": platform.machine()},
            "packages": packages,
            "kernel_variables": {key: value for key, value in variables.items() if value is not None},
            "blas": sorted(kernels["blas"], key=lambda library: json.dumps(library, sort_keys=True)),
            "numpy_simd": kernels["numpy_simd"]}


def _git_revision() -> dict:
    """The package's git revision and whether its sources differ from it (``paper_figures/``
    itself not counted), or Nones outside a clone."""
    root = repository_root()
    if root is None:
        return {"revision": None, "dirty": None}
    def git(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=30)

    try:
        revision = git("rev-parse", "HEAD")
        status = git("status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)paper_figures")
    except (OSError, subprocess.SubprocessError):
        return {"revision": None, "dirty": None}
    if revision.returncode or status.returncode:
        return {"revision": None, "dirty": None}
    return {"revision": revision.stdout.strip(), "dirty": bool(status.stdout.strip())}


def _digest(notebook: Path, fast: bool, environment_: dict | None = None) -> str:
    """The SHA-256 of what a notebook's outputs depend on: its source, the sweeps it names, the
    package's sources, the setting and the environment (:func:`environment` by default)."""
    environment_ = environment() if environment_ is None else environment_
    hasher = hashlib.sha256(notebook.read_bytes())
    for source in _sweep_inputs(notebook):
        hasher.update(source.name.encode())
        hasher.update(source.read_bytes())
    hasher.update(source_digest().encode())
    hasher.update(b"fast" if fast else b"full")
    hasher.update(json.dumps(environment_, sort_keys=True).encode())
    return hasher.hexdigest()


@contextmanager
def _environment(**variables: object) -> Iterator[None]:
    saved = {key: os.environ.get(key) for key in variables}
    os.environ.update({key: str(value) for key, value in variables.items()})
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def _kill_kernels() -> None:
    """Stop any kernel process this process started (after an interrupt left one behind)."""
    try:
        import psutil
    except ImportError:  # pragma: no cover - psutil comes with ipykernel
        return
    for child in psutil.Process().children(recursive=True):
        try:
            if "ipykernel" in " ".join(child.cmdline()):
                child.kill()
        except psutil.Error:
            pass


def _ipc_config(directory: Path) -> Any:  # a traitlets Config
    """Kernel-manager configuration for a kernel reached over IPC (Unix domain sockets) in
    ``directory``, private to this user (mode 0700), instead of TCP on localhost: no port is
    open to other users and ipykernel has no reason to warn that the transport is unencrypted."""
    from traitlets.config import Config

    return Config({"KernelManager": {"transport": "ipc", "ip": str(directory / "kernel")}})


def execute_notebook(notebook: Path, output_dir: Path, fast: bool = False, timeout: int = 3600,
                     manifest: PathLike | None = None, progress: bool | None = None,
                     kernel_log: PathLike | None = None) -> Any:  # an nbformat.NotebookNode
    """Execute one notebook; its figures and CSVs land in ``output_dir``. Returns the executed
    notebook (an ``nbformat.NotebookNode``); raises ``nbclient.exceptions.CellExecutionError``
    when a cell (an assertion) fails, and ``KeyboardInterrupt`` after a Ctrl-C, with the kernel
    shut down. ``manifest``: a file to which the notebook's outputs are appended, one name a line.
    ``progress``: a tqdm bar over the code cells on stderr, by default (None) only when stderr
    is a terminal (tqdm's ``disable=None``: a log file gets no updates), always if True, never if
    False. ``kernel_log``: a file for the kernel process's
    own stdout and stderr (discarded by default)."""
    import jupytext
    from nbclient import NotebookClient

    notebook = Path(notebook).resolve()
    output_dir = Path(output_dir).resolve()
    output_dir.mkdir(parents=True, exist_ok=True)
    nb = jupytext.read(notebook)
    sockets = Path(tempfile.mkdtemp(prefix="ipmd-kernel-"))  # mode 0700
    from tqdm.auto import tqdm

    bar = tqdm(total=sum(cell.cell_type == "code" for cell in nb.cells), desc=notebook.name, unit="cell",
               leave=True, disable=progress_disable(progress))
    client = NotebookClient(
        nb, kernel_name="python3", timeout=timeout, resources={"metadata": {"path": str(notebook.parent)}},
        config=_ipc_config(sockets), on_cell_executed=lambda **_: bar.update(),
    )
    variables: dict[str, object] = dict(IPMD_FIGURES_DIR=output_dir, IPMD_FAST="1" if fast else "0", MPLBACKEND="Agg",
                     SOURCE_DATE_EPOCH="0", PYDEVD_DISABLE_FILE_VALIDATION="1", **pinned_kernels())
    if manifest is not None:
        variables["IPMD_OUTPUT_MANIFEST"] = manifest
    log = open(kernel_log, "ab") if kernel_log is not None else subprocess.DEVNULL
    with _environment(**variables):
        try:
            # The kernel's own stdout/stderr (its start-up chatter, and its complaints when an
            # interrupt closes its sockets) are not the notebook's output, which comes as messages.
            client.execute(stdout=log, stderr=log)
        except BaseException as error:
            # nbclient turns SIGINT into a kernel shutdown, after which the cell fails with
            # DeadKernelError and friends: report all of it as the interrupt it was.
            interrupted = isinstance(error, KeyboardInterrupt) or hasattr(client, "_async_cleanup_kernel_future")
            if interrupted:
                _kill_kernels()
                raise KeyboardInterrupt(f"interrupted while executing {notebook.name}") from None
            raise
        finally:
            bar.close()
            if kernel_log is not None and not isinstance(log, int):  # the file opened above
                log.close()
            shutil.rmtree(sockets, ignore_errors=True)
    return nb


def _read_stamp(stamp: Path) -> dict | None:
    try:
        return json.loads(stamp.read_text())
    except (OSError, ValueError):
        return None


def _up_to_date(stamp: Path, digest: str, output_dir: Path) -> bool:
    """The stamp matches the notebook and package, and every output it vouches for is there
    with the hash it had."""
    recorded = _read_stamp(stamp)
    if not isinstance(recorded, dict) or recorded.get("digest") != digest:
        return False
    outputs = recorded.get("outputs")
    if not isinstance(outputs, dict):
        return False
    for name, expected in outputs.items():
        path = output_dir / name
        if not path.is_file() or sha256(path) != expected:
            return False
    return True


def provenance(output_dir: PathLike, notebooks: Iterable[PathLike], fast: bool,
               environment_: dict | None = None) -> dict:
    """The provenance of ``output_dir``: the setting, the environment (:func:`environment`),
    the lock file's SHA-256, and for every notebook whose stamp is valid the git revision it was
    executed at and the SHA-256 of each file it wrote. The environment is the same for all of
    them: a change to it makes every stamp stale."""
    output_dir = Path(output_dir)
    environment_ = environment() if environment_ is None else environment_
    root = repository_root()
    lock = root / "requirements.lock" if root is not None else None
    executed = {}
    for notebook in notebooks:
        stamp = output_dir / ".stamps" / f"{Path(notebook).stem}.json"
        if _up_to_date(stamp, _digest(Path(notebook), fast, environment_), output_dir):
            recorded = _read_stamp(stamp)
            assert recorded is not None  # _up_to_date has read it
            executed[Path(notebook).name] = {"git": recorded.get("git"), "outputs": recorded["outputs"]}
    return {
        "about": "the environment and the git revision behind the files of this directory, written by "
                 "`ipmd figures` (make figures) after every build",
        "setting": "fast" if fast else "full",
        **environment_,
        "lock": {"file": "requirements.lock",
                 "sha256": sha256(lock) if lock is not None and lock.is_file() else None},
        "notebooks": executed,
    }


def _write_provenance(output_dir: Path, notebooks: Iterable[PathLike], fast: bool, environment_: dict) -> None:
    record = provenance(output_dir, notebooks, fast, environment_)
    atomic_write_text(output_dir / PROVENANCE, json.dumps(record, indent=1, sort_keys=True, ensure_ascii=False) + "\n")


def build(notebooks_dir: PathLike | None = None, output_dir: PathLike | None = None, fast: bool = False,
          force: bool = False, log: Callable[[str], object] = print, progress: bool | None = None) -> list[Path]:
    """Execute every notebook whose stamp is out of date; returns the notebooks executed.

    ``notebooks_dir`` defaults to ``<root>/notebooks`` and ``output_dir`` to
    :func:`default_output` (``paper_figures`` only for the full setting). Everything is checked
    before anything is created: a missing or empty notebooks directory leaves no output
    directory and no stamps behind. ``provenance.json`` is rewritten (atomically) after the
    build, also after a failed one, from the stamps that are then valid. ``progress``: a tqdm
    bar over each notebook's cells, as in :func:`execute_notebook` (None: only on a terminal)."""
    if notebooks_dir is None:
        notebooks_dir = require_repository_root("the default notebooks directory") / "notebooks"
    notebooks = notebook_paths(Path(notebooks_dir))
    output_dir = check_output_dir(Path(output_dir) if output_dir is not None else default_output(fast), "output")
    environment_ = environment()
    revision = _git_revision()
    stamps = output_dir / ".stamps"
    stamps.mkdir(parents=True, exist_ok=True)
    executed = []
    try:
        for notebook in notebooks:
            digest = _digest(notebook, fast, environment_)
            stamp = stamps / f"{notebook.stem}.json"
            if not force and _up_to_date(stamp, digest, output_dir):
                log(f"{notebook.name}: up to date")
                continue
            log(f"{notebook.name}: executing{' (fast)' if fast else ''} …")
            stamp.unlink(missing_ok=True)
            handle, manifest = tempfile.mkstemp(prefix=f".{notebook.stem}.", suffix=".outputs", dir=stamps)
            os.close(handle)
            try:
                execute_notebook(notebook, output_dir, fast=fast, manifest=manifest, progress=progress)
                names = sorted(set(Path(manifest).read_text().split()))
            finally:
                Path(manifest).unlink(missing_ok=True)
            outputs = {name: sha256(output_dir / name) for name in names}
            atomic_write_text(stamp, json.dumps({"digest": digest, "outputs": outputs, "git": revision}, indent=1,
                                                sort_keys=True))
            executed.append(notebook)
    finally:
        _write_provenance(output_dir, notebooks, fast, environment_)
    return executed
