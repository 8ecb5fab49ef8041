"""The application edge: CLI, file formats, the pipeline and Rerun logging."""

__version__ = "0.1.0"
