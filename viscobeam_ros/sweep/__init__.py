"""Parameter sweeps and Monte Carlo studies: SPEC parsing and sampling (:mod:`.spec`), the
definition of a sweep (:mod:`.definition`), one batch of runs and its metrics
(:mod:`.runner`), execution in-process or on Dask (:mod:`.engine`), result files and resume
(:mod:`.output`).  Above ``io``, below ``paper`` and ``cli``; ``viz`` and ``ros`` do not use
it.  Guide: docs/studies.md.
"""
