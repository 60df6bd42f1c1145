"""Persistence of the clinical server: SQL models, engine and sessions, migrations, and the blob store."""
