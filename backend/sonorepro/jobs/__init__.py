"""Background jobs (training). The SQL ``jobs`` table is the source of truth; a queue only carries wake-ups.

Two ways to run them, with the same job code: the embedded worker (a thread in the server, the default) and rq
workers on Redis for a site (``sonorepro worker``). See :mod:`sonorepro.jobs.core` for the guarantees.
"""
