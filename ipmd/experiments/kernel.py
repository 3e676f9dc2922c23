"""The kernel provisioner of this environment's ``python3`` kernel: CurveZMQ keys for every kernel.

JupyterLab's server asks the kernel manager for CurveZMQ keys (``jupyter/jupyter_server_config.json``),
and ``ipmd figures`` talks to its kernels over IPC sockets. A client that configures neither, as
``jupytext --execute`` and ``jupyter nbconvert --execute`` do, would start the kernel over TCP in
plain text, and ipykernel warns so in red ("Kernel is running over TCP without encryption"). The
kernelspec that ``make`` installs names this provisioner (``metadata.kernel_provisioner``), which
asks for the keys whenever the client left transport encryption at its default, ``disabled``;
a client that chose a policy keeps it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from jupyter_client.provisioning import LocalProvisioner

__all__ = ["EncryptedProvisioner", "PROVISIONER_NAME", "use_in_kernelspec"]

#: The provisioner's entry point (group ``jupyter_client.kernel_provisioners``, in pyproject.toml).
PROVISIONER_NAME = "ipmd-encrypted-provisioner"


class EncryptedProvisioner(LocalProvisioner):
    """A ``jupyter_client.provisioning.LocalProvisioner`` whose kernels get CurveZMQ keys
    from the kernel manager unless the client chose a transport-encryption policy itself."""

    async def pre_launch(self, **kwargs: Any) -> dict[str, Any]:
        manager = self.parent
        if (manager is not None and "transport_encryption" not in kwargs
                and getattr(manager, "transport_encryption", "disabled") == "disabled"):
            kwargs["transport_encryption"] = "auto"  # keys when the kernelspec supports curve, as ipykernel's does
        result: dict[str, Any] = await super().pre_launch(**kwargs)
        return result


def use_in_kernelspec(directory: str | Path) -> None:
    """Name the provisioner in the kernelspec of ``directory`` (its ``kernel.json``, rewritten
    atomically): what ``make`` does to the python3 kernel it installs into the venv."""
    import json

    from .._core.io import atomic_write_text

    path = Path(directory) / "kernel.json"
    try:
        spec = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise ValueError(f"kernelspec {str(path)!r}: {error}") from None
    spec.setdefault("metadata", {})["kernel_provisioner"] = {"provisioner_name": PROVISIONER_NAME}
    atomic_write_text(path, json.dumps(spec, indent=1) + "\n")


if __name__ == "__main__":
    import sys

    use_in_kernelspec(sys.argv[1])
