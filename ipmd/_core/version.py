"""The package version, in one place: ``ipmd.__version__`` and the sweep manifests read it."""

__version__ = "0.1.0"
