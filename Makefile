# Every target sets up its own environment: a local .venv with the exact versions of
# requirements.lock and this package (editable), rebuilt from scratch whenever pyproject.toml,
# the lock or the Jupyter configuration in jupyter/ changes. `make lock` refreshes the lock.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip --disable-pip-version-check
STAMP  := $(VENV)/.installed
LOCK   := requirements.lock
# uv installs the lock's wheels, compiling their bytecode as pip does, in 41 s where pip took 77 s
# (160 packages, measured on this project's machine; without the bytecode, 6–9 s, but then every
# process of a fresh clone's tests compiles what it imports). It installs exactly the lock,
# with --no-deps, as pip did.
UV_VERSION := 0.13.15
UV     := $(VENV)/bin/uv pip install --quiet --compile-bytecode --python $(PY) --no-deps
# Jupyter refuses to run as root without --allow-root (CI and containers run as root).
ALLOW_ROOT := $(if $(filter 0,$(shell id -u)),--allow-root)

.PHONY: test test-shuffled bench figures figures-fast check-figures lab lock appendix clean docs docs-serve

# The venv's Jupyter set-up: the python3 kernel registered with this venv's interpreter (so that
# `jupytext --execute` finds the kernel the sources expect), its kernelspec naming the provisioner
# of ipmd.experiments.kernel (CurveZMQ keys for every kernel, so that jupytext's route does not warn
# of plain-text TCP), notebooks/*.py opening as notebooks in JupyterLab (jupyter/overrides.json),
# and the server's kernels on 127.0.0.1 with manager-provisioned CurveZMQ keys
# (jupyter/jupyter_server_config.json).
$(STAMP): pyproject.toml $(LOCK) jupyter/overrides.json jupyter/jupyter_server_config.json
	$(PYTHON) -m venv --clear $(VENV)
	$(PIP) install --quiet uv==$(UV_VERSION)
	$(UV) -r $(LOCK)
	$(UV) -e .
	$(PIP) check
	$(PY) -m ipykernel install --sys-prefix --name python3 --display-name "Python 3 (ipmd)" > /dev/null
	$(PY) -m ipmd.experiments.kernel $(VENV)/share/jupyter/kernels/python3
	mkdir -p $(VENV)/share/jupyter/lab/settings $(VENV)/etc/jupyter
	cp jupyter/overrides.json $(VENV)/share/jupyter/lab/settings/overrides.json
	cp jupyter/jupyter_server_config.json $(VENV)/etc/jupyter/jupyter_server_config.json
	touch $(STAMP)

# Resolve pyproject.toml's dependencies (the dev extra, which holds the notebooks extra) afresh
# in a scratch venv and record their exact versions; the lock is replaced in one rename.
lock:
	@set -e; scratch=$$(mktemp -d); trap 'rm -rf "$$scratch"' EXIT; \
	$(PYTHON) -m venv "$$scratch/venv"; \
	"$$scratch/venv/bin/python" -m pip install --quiet --disable-pip-version-check -e '.[dev]'; \
	{ echo "# Exact versions behind make test and make figures: \`make lock\` rewrites this file."; \
	  echo "# Resolved on $$("$$scratch/venv/bin/python" -c 'import platform; print(platform.python_implementation(), platform.python_version(), platform.system(), platform.machine())')."; \
	  "$$scratch/venv/bin/python" -m pip freeze --disable-pip-version-check --exclude-editable; } > $(LOCK).tmp; \
	mv $(LOCK).tmp $(LOCK); \
	echo "wrote $(LOCK): $$(grep -vc '^#' $(LOCK)) packages"

# The linter (pyproject.toml's [tool.ruff]), the layer contracts ([tool.importlinter]), the type
# checker ([tool.mypy]: ipmd/ fully annotated; its cache in build/, so a second run takes seconds),
# then the tests: one BLAS thread per test worker, two workers on two cores, no oversubscription;
# worksteal re-balances when one worker runs out of tests.
test: $(STAMP)
	$(VENV)/bin/ruff check --no-cache .
	$(VENV)/bin/lint-imports --no-cache
	$(VENV)/bin/mypy
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 $(PY) -m pytest -n 2 --dist worksteal -p no:cacheprovider -p no:randomly

# The tests alone in a shuffled order (pytest-randomly; its seed is printed at the top, and
# RANDOMLY_SEED=N repeats an order): no test may depend on another's having run first (issue 29).
RANDOMLY_SEED ?= $(shell od -An -N4 -tu4 /dev/urandom | tr -d ' ')
test-shuffled: $(STAMP)
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 $(PY) -m pytest -n 2 --dist worksteal -p no:cacheprovider \
	    -p randomly --randomly-seed=$(RANDOMLY_SEED)

# Execute every notebook whose source, the package or the environment changed; figures, PDFs,
# CSVs and provenance.json land in paper_figures/. Any failing assertion fails the target.
figures: $(STAMP)
	$(PY) -m ipmd figures

# Where make figures cannot give the committed bytes (another architecture or BLAS, or a kernel
# forced with OPENBLAS_CORETYPE): build into build/figures-check/ and compare every table with the
# committed one within the tolerances of notebooks/tolerances.toml (docs/figures.md).
check-figures: $(STAMP)
	$(PY) -m ipmd figures --check

# The fast setting, into build/figures-fast/ (never into paper_figures/).
figures-fast: $(STAMP)
	$(PY) -m ipmd figures --fast

# JupyterLab on 127.0.0.1, the notebooks' sources opening as notebooks. LAB_ARGS adds options,
# e.g. make lab LAB_ARGS=--no-browser.
lab: $(STAMP)
	$(VENV)/bin/jupyter lab $(ALLOW_ROOT) --ServerApp.root_dir=$(CURDIR) \
	    --ServerApp.default_url=/lab/tree/notebooks $(LAB_ARGS)

# Every performance target, as ratios against a baseline run in the same process; and how long
# each command the pages show takes (benchmarks/bench_commands.py writes build/bench/commands.csv),
# and what the actor-critic's records cost (build/bench/actor_critic.csv).
bench: $(STAMP)
	$(PY) benchmarks/bench_core.py
	$(PY) benchmarks/bench_solvers.py
	$(PY) benchmarks/bench_sweep.py
	$(PY) benchmarks/bench_actor_critic.py
	$(PY) benchmarks/bench_commands.py
	$(PY) benchmarks/bench_env.py
	$(PY) benchmarks/bench_optimum.py
	$(PY) benchmarks/bench_monte_carlo.py

# The documentation site into build/docs/, offline and strict: every warning an error (-W, all of
# them reported: --keep-going), every cross-reference resolved (-n), always from scratch (-E, a
# fresh output directory: an incremental build would not repeat the warnings of unchanged pages).
# docs-serve serves it on 127.0.0.1 (DOCS_PORT, default 8000).
DOCS_PORT ?= 8000
docs: $(STAMP)
	rm -rf build/docs build/docs-doctrees
	$(PY) -m sphinx -W --keep-going -n -q -E -d build/docs-doctrees -b html docs build/docs

docs-serve: $(STAMP)
	$(PY) -m http.server --bind 127.0.0.1 --directory build/docs $(DOCS_PORT)

# Appendix A's own code (Tk, SLSQP; 600 updates): outside CI, needs Xvfb (apt-get install xvfb).
# It takes about 10 minutes (issue 23's measure; 6 min on a busy 2-core machine with one BLAS
# thread, and 24 min there with OpenBLAS's two threads, hence OPENBLAS_NUM_THREADS=1). It writes
# build/appendix/appendix_run.csv and .log; only `make appendix UPDATE=1` rewrites the committed
# reference/appendix_a/appendix_run.csv and .log. SLSQP's path depends on the BLAS kernel and
# thread count, so a run elsewhere can differ from the committed one (as the figures' SLSQP line).
APPENDIX_OUT := $(if $(UPDATE),$(CURDIR)/reference/appendix_a,$(CURDIR)/build/appendix)
appendix: $(STAMP)
	mkdir -p $(APPENDIX_OUT)
	cd reference/appendix_a && OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 \
	  xvfb-run -a $(CURDIR)/$(PY) run_appendix.py 100 $(APPENDIX_OUT)/appendix_run.csv

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis build
