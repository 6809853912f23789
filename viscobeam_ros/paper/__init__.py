"""The paper reproduced and checked: its figures (:mod:`.figures`, :mod:`.spinup`), the
validation table (:mod:`.validation`) and its discrepancies (:mod:`.discrepancies`).

Results are data (:class:`~viscobeam_ros.viz.spec.FigureData`, rows), drawn by the CLI.
Discussion: docs/paper-notes.md and docs/validation.md.
"""
