"""The batch engines, one module each, found by name (see :mod:`agrisort_logs.batch.executor`).

- :mod:`~agrisort_logs.batch.engines.local`: a process pool on this machine (the default);
- :mod:`~agrisort_logs.batch.engines.ray`: Ray remote tasks, on a local cluster or a cluster joined.
"""

__all__: list[str] = []
