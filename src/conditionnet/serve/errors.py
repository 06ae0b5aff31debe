"""Errors a request can cause: each becomes a 4xx answer whose `detail` names the field and the fix."""

from __future__ import annotations


class RequestError(Exception):
    """Bad input: answered with `status` (400 unless said otherwise) and `detail`."""

    def __init__(self, detail: str, status: int = 400):
        super().__init__(detail)
        self.detail, self.status = detail, status
