"""The monitoring service (`conditionnet serve`): the Predictor and `LiveMonitor` behind an HTTP API.

`create_app(model, limits)` builds the FastAPI app (`serve/app.py`); `ServeLimits` bounds every request;
`NewestFrameGate` runs one inference at a time with the newest-frame rule. Importing it loads FastAPI,
never torch: the model is passed in.
"""

from .app import create_app
from .gate import NewestFrameGate
from .limits import ServeLimits

__all__ = ["NewestFrameGate", "ServeLimits", "create_app"]
