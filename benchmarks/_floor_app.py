"""The framework's floor for ``benchmarks/api.py``: a FastAPI app whose one endpoint does nothing, no database.

Measured under the same load as the server, it says what this machine allows any FastAPI server at that
concurrency (the server's figures above it are the cost of its own work: credentials, queries, answers).
"""

from fastapi import FastAPI

app = FastAPI()


@app.get("/floor")
async def floor() -> dict[str, str]:
    """Answers at once."""
    return {"message": "ok"}
