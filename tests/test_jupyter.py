"""Jupyter as users use it: a real JupyterLab server (the one `make lab` starts, with this
environment's configuration) opens the jupytext sources as notebooks and runs one through a
kernel session over its REST and websocket APIs; `jupytext --execute` finds the kernel the
sources expect."""

from __future__ import annotations

import asyncio
import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
import uuid
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
NOTEBOOKS = sorted(p.name for p in (ROOT / "notebooks").glob("*.py") if not p.name.startswith("_"))


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class _Server:
    """`jupyter lab` on 127.0.0.1 with a token, as `make lab` runs it; stopped by its PID."""

    def __init__(self, tmp_path: Path):
        self.port, self.token = _free_port(), secrets.token_hex(16)
        self.log_path = tmp_path / "server.log"
        env = {**os.environ, "JUPYTER_CONFIG_DIR": str(tmp_path / "user-config"),  # no ~/.jupyter
               "JUPYTER_RUNTIME_DIR": str(tmp_path / "rt"), "IPMD_FAST": "1",
               "IPMD_FIGURES_DIR": str(tmp_path / "figures"), "MPLBACKEND": "Agg"}
        command = [sys.executable, "-m", "jupyterlab", "--no-browser", f"--ServerApp.port={self.port}",
                   "--ServerApp.port_retries=0", f"--IdentityProvider.token={self.token}",
                   f"--ServerApp.root_dir={ROOT}"] + (["--allow-root"] if os.geteuid() == 0 else [])
        self.log = open(self.log_path, "wb")
        self.process = subprocess.Popen(command, stdout=self.log, stderr=subprocess.STDOUT, env=env,
                                        stdin=subprocess.DEVNULL)
        deadline = time.monotonic() + 60
        while True:
            try:
                self.get("api/status")
                break
            except (OSError, urllib.error.URLError):
                if self.process.poll() is not None or time.monotonic() > deadline:
                    self.stop()
                    raise RuntimeError(f"the server did not start:\n{self.log_path.read_text()[-3000:]}") from None
                time.sleep(0.3)

    def request(self, method: str, path: str, body=None, token=True):
        request = urllib.request.Request(f"http://127.0.0.1:{self.port}/{path}", method=method,
                                         data=None if body is None else json.dumps(body).encode())
        if token:
            request.add_header("Authorization", f"token {self.token}")
        with urllib.request.urlopen(request, timeout=30) as response:
            text = response.read().decode()
            return json.loads(text) if text else None

    def get(self, path: str, **options):
        return self.request("GET", path, **options)

    def kernels(self) -> list[int]:
        import psutil

        return [child.pid for child in psutil.Process(self.process.pid).children(recursive=True)
                if "ipykernel" in " ".join(child.cmdline())]

    def stop(self) -> None:
        if self.process.poll() is None:
            os.kill(self.process.pid, signal.SIGTERM)  # the server shuts its kernels down, then exits
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.kill(self.process.pid, signal.SIGKILL)
                self.process.wait(timeout=10)
        self.log.close()


@pytest.fixture
def server(tmp_path):
    server = _Server(tmp_path)
    try:
        yield server
    finally:
        kernels = server.kernels() if server.process.poll() is None else []
        server.stop()
        for pid in kernels:  # a kernel the server failed to stop (it should not happen)
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


async def _run_cells(port: int, token: str, kernel_id: str, cells: list[str], timeout: float = 120) -> list[dict]:
    """Execute ``cells`` one after another over the kernel's websocket; returns the replies
    (with the streams each cell printed)."""
    from tornado.httpclient import HTTPRequest
    from tornado.websocket import websocket_connect

    url = f"ws://127.0.0.1:{port}/api/kernels/{kernel_id}/channels?session_id={uuid.uuid4().hex}"
    connection = await websocket_connect(HTTPRequest(url, headers={"Authorization": f"token {token}"}))
    replies = []
    try:
        for code in cells:
            msg_id = uuid.uuid4().hex
            connection.write_message(json.dumps({
                "header": {"msg_id": msg_id, "msg_type": "execute_request", "username": "test", "session": msg_id,
                           "version": "5.3", "date": ""},
                "parent_header": {}, "metadata": {}, "channel": "shell", "buffers": [],
                "content": {"code": code, "silent": False, "store_history": False, "user_expressions": {},
                            "allow_stdin": False, "stop_on_error": True},
            }))
            printed, errors, reply, idle = [], [], None, False
            while reply is None or not idle:
                raw = await asyncio.wait_for(connection.read_message(), timeout)
                assert raw is not None, "the kernel's websocket closed"
                message = json.loads(raw)
                if message["parent_header"].get("msg_id") != msg_id:
                    continue
                kind = message["header"]["msg_type"]
                if kind == "stream":
                    printed.append(message["content"]["text"])
                    if message["content"]["name"] == "stderr":
                        errors.append(message["content"]["text"])
                elif kind == "error":
                    printed.append("\n".join(message["content"]["traceback"]))
                elif kind == "execute_reply":
                    reply = message["content"]
                elif kind == "status" and message["content"]["execution_state"] == "idle":
                    idle = True
            replies.append({**reply, "printed": "".join(printed), "stderr": "".join(errors)})
            if reply["status"] != "ok":
                break
    finally:
        connection.close()
    return replies


def test_lab_opens_sources_as_notebooks_and_runs_one_through_a_kernel(server, tmp_path):
    with pytest.raises(urllib.error.HTTPError) as refused:  # the token is required
        server.get("api/contents/notebooks", token=False)
    assert refused.value.code == 403
    for name in NOTEBOOKS:  # jupytext's contents manager: every source is a notebook
        model = server.get(f"api/contents/notebooks/{name}?content=1")
        assert model["type"] == "notebook", name
        assert any(cell["cell_type"] == "code" for cell in model["content"]["cells"]), name
    model = server.get("api/contents/notebooks/figure_4_1_gridworlds.py?content=1")
    # Saving from JupyterLab writes the same percent script back (no metadata header, no outputs):
    # saved as a copy under build/ (ignored by git), never over the committed source.
    copy = f"build/test-jupyter-{os.getpid()}/figure_4_1_gridworlds.py"
    (ROOT / copy).parent.mkdir(parents=True, exist_ok=True)
    try:
        server.request("PUT", f"api/contents/{copy}",
                       {"type": "notebook", "format": "json", "content": model["content"]})
        assert (ROOT / copy).read_text() == (ROOT / "notebooks" / "figure_4_1_gridworlds.py").read_text()
    finally:
        (ROOT / copy).unlink(missing_ok=True)
        (ROOT / copy).parent.rmdir()
    session = server.request("POST", "api/sessions", {"path": "notebooks/figure_4_1_gridworlds.py", "type": "notebook",
                                                      "name": "", "kernel": {"name": "python3"}})
    probe = ("import os, sys\nfrom ipykernel.kernelapp import IPKernelApp\napp = IPKernelApp.instance()\n"
             "print(os.getcwd(), app.transport, app.curve_secretkey is not None, sys.executable)")
    cells = [probe] + [cell["source"] for cell in model["content"]["cells"] if cell["cell_type"] == "code"]
    replies = asyncio.run(_run_cells(server.port, server.token, session["kernel"]["id"], cells))
    assert [reply["status"] for reply in replies] == ["ok"] * len(cells), replies[-1]["printed"]
    # A clean lab: no cell writes to stderr (a TqdmWarning without ipywidgets, a deprecation, …)
    assert [reply["stderr"] for reply in replies] == [""] * len(cells), [r["stderr"] for r in replies]
    cwd, transport, encrypted, executable = replies[0]["printed"].split()
    assert Path(cwd) == ROOT / "notebooks"  # the kernel runs beside the notebook, as in make figures
    assert Path(executable).resolve() == Path(sys.executable).resolve()
    # jupyter/jupyter_server_config.json: CurveZMQ keys from the kernel manager, or IPC sockets
    assert transport == "ipc" or encrypted == "True", (transport, encrypted)
    assert (tmp_path / "figures" / "figure_4_1.png").stat().st_size > 0  # the notebook ran, fast, into tmp
    server.request("DELETE", f"api/sessions/{session['id']}")
    pid = server.process.pid
    server.stop()
    assert server.process.returncode is not None and pid == server.process.pid
    log = server.log_path.read_text()
    assert "Kernel is running over TCP" not in log and "Jupytext Server Extension" in log
    assert f"http://127.0.0.1:{server.port}/" in log  # bound to the loopback address


def test_jupytext_execute_finds_the_kernel_every_source_expects(tmp_path):
    """`jupytext --to notebook --execute notebooks/X.py` picks the kernel of this environment for
    every source; one runs end to end (fast) and its .ipynb is one git ignores."""
    import jupytext
    from jupytext.kernels import kernelspec_from_language

    for name in NOTEBOOKS:
        notebook = jupytext.read(ROOT / "notebooks" / name)
        language = notebook.metadata.get("jupytext", {}).get("main_language") or notebook.metadata.get(
            "kernelspec", {}).get("language", "python")
        spec = notebook.metadata.get("kernelspec") or kernelspec_from_language(language)
        assert spec["name"] == "python3", name
    source = tmp_path / "figure_4_1_gridworlds.py"
    source.write_text((ROOT / "notebooks" / "figure_4_1_gridworlds.py").read_text())
    jupytext_cli = Path(sys.executable).with_name("jupytext")
    env = {**os.environ, "IPMD_FAST": "1", "IPMD_FIGURES_DIR": str(tmp_path / "figures"), "MPLBACKEND": "Agg"}
    done = subprocess.run([str(jupytext_cli), "--to", "notebook", "--execute", str(source)], capture_output=True,
                          text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    # No warning on this route either: the kernelspec's provisioner (ipmd.experiments.kernel) gives
    # the kernel CurveZMQ keys, so ipykernel has no plain-text TCP to warn about.
    assert "WARNING" not in done.stderr and "Warning" not in done.stderr, done.stderr[-3000:]
    executed = json.loads(source.with_suffix(".ipynb").read_text())
    streams = [output for cell in executed["cells"] for output in cell.get("outputs", [])
               if output["output_type"] == "stream" and output["name"] == "stderr"]
    assert streams == [], streams
    assert executed["metadata"]["kernelspec"]["name"] == "python3"
    assert all(cell.get("execution_count") for cell in executed["cells"] if cell["cell_type"] == "code")
    assert (tmp_path / "figures" / "figure_4_1.png").stat().st_size > 0
    ignored = subprocess.run(["git", "check-ignore", "-q", "notebooks/figure_4_1_gridworlds.ipynb"], cwd=ROOT)
    if (ROOT / ".git").exists():
        assert ignored.returncode == 0, "generated .ipynb files must be ignored by git"
