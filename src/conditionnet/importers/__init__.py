"""Importers: turn real robot recordings (FAILURE, INVERSE_TAS, REASSEMBLE, LeRobot, plain folders) into
conditionnet datasets. `import_dataset(format, src, out, ...)` is the entry point; see docs/import.md.

Modules import their heavy dependencies (PyAV, h5py, pyarrow) inside functions, so this package loads fast.
"""

from .common import ENCODER_SIZE, ImportInputError, ImportOptions, ImportReport, fit_to_encoder, read_segments_csv
from .api import FORMATS, import_dataset

__all__ = [
    "ENCODER_SIZE",
    "FORMATS",
    "ImportInputError",
    "ImportOptions",
    "ImportReport",
    "fit_to_encoder",
    "import_dataset",
    "read_segments_csv",
]
