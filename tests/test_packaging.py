"""The sdist and the wheel (issue 23), built here the way ``python -m build`` builds them: the sdist
from a copy of the source tree with a checkout's usual junk planted in it, the wheel from the
unpacked sdist, each by pyproject.toml's build backend installed apart (the venv's own setuptools
may predate PEP 639, which needs 77).

The sdist must hold every source file, so that ``make test`` runs from it (MANIFEST.in), and none
of the junk; the wheel must hold the package, every subpackage and the ``py.typed`` marker, and
nothing else; both must carry the one version of ipmd/_core/version.py. About 7 s, most of it
pip installing the backend.

The wheel must also work alone (issue 29): installed into a fresh virtual environment with the
core dependencies only (pyproject's ``dependencies`` and what they require, at the versions of
requirements.lock, installed by uv with ``--no-deps`` as the Makefile does, from uv's cache when
it holds them), ``ipmd cite`` prints the citation and every command that needs an extra refuses
in one line naming it, before it writes anything."""

import email
import email.message
import fnmatch
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tarfile
import tomllib
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest

import ipmd

ROOT = Path(__file__).parents[1]

# What building or running a checkout leaves in it, planted in the copy the sdist is built from.
JUNK = [
    "build/lib/ipmd/__init__.py",
    "dist/ipmd-0.0.0.tar.gz",
    ".venv/bin/python",
    ".git/HEAD",
    ".pytest_cache/v/cache/nodeids",
    ".hypothesis/examples/0/1",
    ".ruff_cache/CACHEDIR.TAG",
    "ipmd/__pycache__/cli.cpython-311.pyc",
    "ipmd/_core/__pycache__/version.cpython-311.pyc",
    "tests/__pycache__/conftest.cpython-311-pytest-9.0.pyc",
    "notebooks/theory.ipynb",
    "notebooks/.ipynb_checkpoints/theory-checkpoint.py",
    "docs/notebooks/theory.ipynb",
    "docs/_generated/cli_help.txt",
    "notebooks/sweeps/scaling_tau/runs/0123abcd.parquet",
    "notebooks/sweeps/scaling_tau/problems/0123abcd.npz",
    "paper_figures/.stamps/theory.json",
    "paper_figures/.sweeps/scaling_tau/manifest.json",
    "reference/appendix_a/Results/f.png",
    "reference/appendix_a/out/run.csv",
]
# The same, as patterns (fnmatch's * spans folders): a file matching one is never a source file.
JUNK_PATTERNS = [
    "build/*", "dist/*", ".venv/*", ".git/*", ".pytest_cache/*", ".hypothesis/*", ".ruff_cache/*",
    "__pycache__/*", "*/__pycache__/*", "*.py[cod]", "*.ipynb", "*/.ipynb_checkpoints/*",
    "docs/_generated/*", "notebooks/sweeps/*/runs/*", "notebooks/sweeps/*/problems/*",
    "paper_figures/.stamps/*", "paper_figures/.sweeps/*",
    "reference/appendix_a/Results/*", "reference/appendix_a/out/*",
]
# What the sdist build writes beside the sources.
GENERATED = ["PKG-INFO", "setup.cfg", "ipmd.egg-info/*"]
# The files make test needs from the sdist (every one a source file, so also checked above; named
# here so that a change to the source listing cannot drop them unnoticed).
KEY_FILES = [
    "pyproject.toml", "MANIFEST.in", "Makefile", "requirements.lock", "README.md", "LICENSE",
    "CITATION.cff", "CHANGELOG.md", ".ci/run", "ipmd/py.typed", "tests/conftest.py",
    "benchmarks/bench_core.py", "reference/appendix_a/RL_brain.py", "reference/appendix_a/appendix_run.csv",
    "docs/conf.py", "docs/index.md", "jupyter/overrides.json", "jupyter/jupyter_server_config.json",
    "notebooks/theory.py", "notebooks/sweeps/scaling_tau/runs.parquet", "paper_figures/provenance.json",
]
SUBPACKAGES = ["_core", "schedules", "problems", "evaluation", "sampling", "solvers", "theory", "experiments"]


def _is_junk(name: str) -> bool:
    return any(fnmatch.fnmatch(name, pattern) for pattern in JUNK_PATTERNS)


def _source_files() -> list[str]:
    """Every source file: git's tracked files in a checkout; in an unpacked sdist (no .git), its files
    less what the build and ``make test`` add."""
    if (ROOT / ".git").exists() and shutil.which("git"):
        listed = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
        names = [name for name in listed.decode().split("\0") if name]
    else:
        names = []
        for folder, dirs, files in os.walk(ROOT):
            here = Path(folder).relative_to(ROOT)
            dirs[:] = [d for d in dirs if not _is_junk(f"{(here / d).as_posix()}/x")]
            names += [(here / file).as_posix() for file in files]
        names = [name for name in names if not any(fnmatch.fnmatch(name, g) for g in GENERATED)]
    # a file deleted in the working tree but not yet in git is no longer a source
    return sorted(name for name in names if (ROOT / name).is_file() and not _is_junk(name))


def _version_source() -> str:
    spec = importlib.util.spec_from_file_location("_version", ROOT / "ipmd" / "_core" / "version.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.__version__


@dataclass(frozen=True)
class Built:
    sources: list[str]
    version: str
    sdist: list[str]  # names inside the sdist's top folder
    sdist_top: set[str]  # the sdist's top folders
    pkg_info: email.message.Message
    wheel: list[str]
    metadata: email.message.Message
    wheel_path: Path


def _hook(backend: str, hook: str, path: Path, out: Path, backend_site: Path) -> str:
    """Run one PEP 517 hook of ``backend`` in ``path``, seeing only ``backend_site`` (no site-packages,
    as build's isolated environment); the file name it built."""
    code = "import importlib, sys; print(getattr(importlib.import_module(sys.argv[1]), sys.argv[2])(sys.argv[3]))"
    done = subprocess.run([sys.executable, "-S", "-c", code, backend, hook, str(out)], cwd=path,
                          env={**os.environ, "PYTHONPATH": str(backend_site)}, capture_output=True, text=True)
    assert done.returncode == 0, f"{hook} failed:\n{done.stdout}\n{done.stderr}"
    return done.stdout.strip().splitlines()[-1]


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Built:
    tmp = tmp_path_factory.mktemp("packaging")
    sources = _source_files()
    source = tmp / "source"
    for name in sources:
        (source / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, source / name)
    for name in JUNK:
        assert _is_junk(name), name
        (source / name).parent.mkdir(parents=True, exist_ok=True)
        (source / name).write_text("junk\n")

    system = tomllib.loads((ROOT / "pyproject.toml").read_text())["build-system"]
    backend_site = tmp / "backend"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--disable-pip-version-check", "--no-compile",
                    "--target", str(backend_site), *system["requires"]], check=True, capture_output=True)

    out = tmp / "dist"
    out.mkdir()
    sdist = out / _hook(system["build-backend"], "build_sdist", source, out, backend_site)
    with tarfile.open(sdist) as archive:
        members = [member.name for member in archive.getmembers() if member.isfile()]
        archive.extractall(tmp / "unpacked", filter="data")
    top = {name.split("/", 1)[0] for name in members}
    (unpacked,) = (tmp / "unpacked").iterdir()
    wheel = out / _hook(system["build-backend"], "build_wheel", unpacked, out, backend_site)
    with zipfile.ZipFile(wheel) as archive:
        wheel_names = archive.namelist()
        metadata = next(name for name in wheel_names if name.endswith(".dist-info/METADATA"))
        metadata = email.message_from_bytes(archive.read(metadata))
    return Built(sources=sources, version=_version_source(), sdist=sorted(name.split("/", 1)[1] for name in members),
                 sdist_top=top, pkg_info=email.message_from_bytes((unpacked / "PKG-INFO").read_bytes()),
                 wheel=wheel_names, metadata=metadata, wheel_path=wheel)


def test_the_source_listing_sees_the_key_files_and_no_junk():
    sources = _source_files()
    assert set(KEY_FILES) <= set(sources), sorted(set(KEY_FILES) - set(sources))
    assert not [name for name in sources if _is_junk(name)]
    # a sweep's runs/ folder is junk, its committed tables beside it are not
    assert _is_junk("notebooks/sweeps/scaling_tau/runs/x.parquet")
    assert not _is_junk("notebooks/sweeps/scaling_tau/runs.parquet")


def test_the_sdist_holds_every_source_file_and_no_junk(built):
    assert built.sdist_top == {f"ipmd-{built.version}"}
    generated = [name for name in built.sdist if any(fnmatch.fnmatch(name, g) for g in GENERATED)]
    held = set(built.sdist) - set(generated)
    assert sorted(set(built.sources) - held) == [], "source files missing from the sdist (MANIFEST.in)"
    assert sorted(held - set(built.sources)) == [], "files in the sdist that are not sources"
    assert not set(JUNK) & set(built.sdist)
    assert set(KEY_FILES) <= held


def test_the_wheel_holds_the_package_its_subpackages_and_py_typed(built):
    dist_info = f"ipmd-{built.version}.dist-info/"
    assert all(name.startswith(("ipmd/", dist_info)) for name in built.wheel), "only the package and its metadata"
    modules = [name for name in built.sources if name.startswith("ipmd/") and name.endswith(".py")]
    assert sorted(set(modules) - set(built.wheel)) == []
    # every folder of the package is a package, the layers' among them (a folder without __init__.py
    # would be left out of the wheel by packages.find)
    folders = {Path(name).parent.as_posix() for name in modules}
    assert {f"ipmd/{subpackage}" for subpackage in SUBPACKAGES} <= folders
    for folder in sorted(folders):
        assert f"{folder}/__init__.py" in built.wheel, folder
    assert "ipmd/py.typed" in built.wheel
    assert {"ipmd/_core/CITATION.cff", "ipmd/_core/citation.bib"} <= set(built.wheel)  # ipmd cite from the wheel
    assert f"{dist_info}licenses/LICENSE" in built.wheel
    assert not [name for name in built.wheel if _is_junk(name)]


def test_the_metadata_carries_the_one_version_and_the_pep_639_licence(built):
    for metadata in (built.pkg_info, built.metadata):
        assert metadata["Version"] == built.version == ipmd.__version__
        assert metadata["License-Expression"] == "MIT" and metadata.get_all("License-File") == ["LICENSE"]
        classifiers = metadata.get_all("Classifier")
        assert "Typing :: Typed" in classifiers and "Intended Audience :: Science/Research" in classifiers
        assert not [c for c in classifiers if c.startswith("License ::")]
        assert {f"Programming Language :: Python :: 3.{minor}" for minor in (11, 12, 13)} <= set(classifiers)
        assert metadata["Author"] == "The ipmd developers" and metadata["Requires-Python"] == ">=3.11"
        assert metadata.get_all("Project-URL") is None  # none exists yet
        assert 'ipywidgets>=8; extra == "notebooks"' in metadata.get_all("Requires-Dist")


def test_the_readme_as_a_package_index_shows_it_links_only_files_the_sdist_holds(built):
    """The long description is the README; its relative links and images resolve in the unpacked sdist
    (which holds docs/ and paper_figures/). A package index shows them broken: there is no public
    repository to make them absolute against yet (no [project.urls])."""
    description = built.pkg_info.get_payload(decode=True).decode("utf-8")
    assert description.strip() == (ROOT / "README.md").read_text().strip()
    targets = re.findall(r"!?\[[^\]]*\]\(([^)\s]+)\)", description)
    relative = [t.split("#", 1)[0] for t in targets if not re.match(r"^([a-z][a-z0-9+.-]*:|#)", t)]
    assert "paper_figures/figure_4_2.png" in relative and "docs/theory.md" in relative
    assert sorted(set(relative) - set(built.sdist)) == []


def _lock() -> dict[str, str]:
    """{canonical name: version} of requirements.lock."""
    from packaging.utils import canonicalize_name

    pins = {}
    for line in (ROOT / "requirements.lock").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, version = line.split("==")
            pins[canonicalize_name(name)] = version.strip()
    return pins


def _core_closure() -> dict[str, str]:
    """pyproject's ``dependencies`` and, recursively, what each requires without extras (the
    environment markers evaluated here), each at its version in requirements.lock: what
    ``pip install ipmd`` would install."""
    from importlib import metadata

    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    pins, closure = _lock(), {}
    pending = [Requirement(text) for text in tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
               ["dependencies"]]
    while pending:
        requirement = pending.pop()
        if requirement.marker is not None and not requirement.marker.evaluate({"extra": ""}):
            continue  # another platform's, or an extra's
        name = canonicalize_name(requirement.name)
        if name in closure:
            continue
        assert name in pins, f"{name}, a core dependency, is not in requirements.lock"
        assert pins[name] in requirement.specifier or not requirement.specifier, (name, pins[name])
        closure[name] = pins[name]
        # the lock's version is the one installed here (make's venv), so its metadata names its requirements
        assert metadata.version(requirement.name) == pins[name], name
        pending += [Requirement(text) for text in metadata.requires(requirement.name) or []]
    return closure


def test_the_core_closure_holds_the_core_dependencies_and_none_of_the_extras():
    closure = _core_closure()
    assert {"numpy", "scipy", "pandas", "matplotlib", "numba", "llvmlite", "tqdm"} <= set(closure)
    assert not {"pyyaml", "jupytext", "nbclient", "ipykernel", "dask", "distributed", "kvxopt"} & set(closure)


@pytest.fixture(scope="module")
def core_venv(built, tmp_path_factory) -> Path:
    """A virtual environment holding the wheel and the core dependencies only: its bin/."""
    uv = Path(sys.executable).with_name("uv")
    if not uv.is_file():
        pytest.skip("no uv in this environment (the Makefile installs it into .venv)")
    venv = tmp_path_factory.mktemp("core") / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, capture_output=True)
    pins = [f"{name}=={version}" for name, version in sorted(_core_closure().items())]
    install = [str(uv), "pip", "install", "--quiet", "--no-deps", "--python", str(venv / "bin" / "python"),
               *pins, str(built.wheel_path)]
    done = subprocess.run([*install, "--offline"], capture_output=True, text=True, timeout=300)
    if done.returncode != 0:  # uv's cache lacks a wheel of the lock: fetch it
        done = subprocess.run(install, capture_output=True, text=True, timeout=300)
        # A failure, not a skip: the wheel-alone check must not pass without running (issue 29).
        assert done.returncode == 0, f"the core dependencies could not be installed: {done.stderr.strip()[-300:]}"
    return venv / "bin"


def _in(venv_bin: Path, cwd: Path, *argv: str) -> subprocess.CompletedProcess:
    """``ipmd ARGV`` of the core environment, run in ``cwd``: nothing of this checkout or its venv on the path."""
    env = {key: value for key, value in os.environ.items()
           if key not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV") and not key.startswith("IPMD_")}
    env.update(PYTHONNOUSERSITE="1", PATH=f"{venv_bin}{os.pathsep}{env.get('PATH', '')}")
    return subprocess.run([str(venv_bin / "ipmd"), *argv], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300)


def test_the_wheel_alone_cites_and_refuses_what_needs_an_extra_before_writing(core_venv, tmp_path):
    from ipmd._core.citation import bibtex, load_cff

    python = core_venv / "python"
    # the environment is what it claims: the wheel's ipmd, outside any clone, and no extra installed
    code = ("import importlib.util as u, ipmd; print(ipmd.__file__); "
            "print(*[m for m in ('yaml', 'jupytext', 'nbclient', 'dask', 'kvxopt') if u.find_spec(m)])")
    probe = subprocess.run([str(python), "-c", code], cwd=tmp_path, capture_output=True, text=True,
                           env={"PATH": os.environ.get("PATH", "")})
    assert probe.returncode == 0, probe.stderr
    where, extras = probe.stdout.splitlines()
    assert Path(where).is_relative_to(core_venv.parent) and extras == ""

    done = _in(core_venv, tmp_path, "cite")
    assert (done.returncode, done.stderr) == (0, "")
    assert done.stdout == bibtex(load_cff(ROOT / "CITATION.cff"))  # the repository's file, read here with PyYAML
    done = _in(core_venv, tmp_path, "cite", "--format", "cff")
    assert (done.returncode, done.stdout) == (0, (ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    done = _in(core_venv, tmp_path, "cite", "--cff", str(ROOT / "CITATION.cff"))
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "pip install pyyaml" in done.stderr

    spec = tmp_path / "spec.toml"
    spec.write_text('name = "wheel"\nseeds = 1\n[problem]\ntasks = "thesis:n=2"\ngamma = 0.9\n'
                    '[solver]\nmethod = "ipmd"\norder = "cyclic"\nstep = "thesis"\niterations = 3\n')
    refusals = {
        "ipmd[notebooks]": ["figures", "--fast", "--notebooks", str(ROOT / "notebooks"), "--output", "figs"],
        "ipmd[dask]": ["sweep", str(spec), "--out", "figs", "--scheduler", "local"],
    }
    for extra, argv in refusals.items():
        done = _in(core_venv, tmp_path, *argv)
        assert done.returncode == 2, (argv, done.stderr)
        assert done.stdout == "" and done.stderr.count("\n") == 1 and f"pip install '{extra}'" in done.stderr, argv
        assert sorted(path.name for path in tmp_path.iterdir()) == ["spec.toml"], argv  # nothing written
    # and a computation runs (about 3 s of CPU: numpy, scipy and numba imported for the first time)
    done = _in(core_venv, tmp_path, "run", "--tasks", "thesis:n=2", "--iterations", "2", "--no-optimum",
               "--out", "run.csv")
    assert done.returncode == 0, done.stderr
    header, *rows = (tmp_path / "run.csv").read_text().splitlines()
    assert header.startswith("method,k,task,") and [row.split(",")[1] for row in rows] == ["0", "1"]
    # the bound and a one-run sweep, as the README says a wheel with the core dependencies runs them
    done = _in(core_venv, tmp_path, "bound", "--N", "6", "--tau", "6", "--gamma", "0.99", "--k", "600")
    assert done.returncode == 0 and "Theorem 3.6" in done.stdout, done.stderr
    done = _in(core_venv, tmp_path, "sweep", str(spec), "--out", "swept", "--jobs", "1", "--quiet")
    assert done.returncode == 0, done.stderr
    written = {path.name for path in (tmp_path / "swept").iterdir()}
    assert {"results.parquet", "runs.parquet", "manifest.json"} <= written
