"""One short router per resource under ``/api/v1``."""
