"""The REST API (``/api/v1``) and the live-telemetry WebSocket. Routers do HTTP only; workflows are services."""
