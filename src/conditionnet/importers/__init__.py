"""Importers: turn real robot recordings (FAILURE, INVERSE_TAS, REASSEMBLE, LeRobot, plain folders) into
conditionnet datasets. `import_dataset(format, src, out, ...)` is the entry point; see docs/import.md.

Modules import their heavy dependencies (PyAV, h5py, pyarrow) inside functions, so this package loads fast.
Each format's module only plans (`plans.EpisodePlan`); what they share: `errors`, `frames` (image and video
reading, the resize rule), `timing` (frame rates, resampling), `segments_csv`, `report`, and `checks` and
`writing` (every plan checked, then written). The command line (`conditionnet data import`) lives in
`conditionnet.scripts.data`.
"""

from .api import FORMATS, import_dataset
from .errors import ImportInputError
from .frames import ENCODER_SIZE, fit_to_encoder
from .report import ImportReport
from .segments_csv import read_segments_csv
from .writing import ImportOptions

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
