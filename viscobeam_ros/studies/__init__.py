"""The studies behind the generated documents, and the one command that regenerates every
generated document of the repository (``./dev docs``; :mod:`.documents`).

The top layer: a study may use the command line (the Monte Carlo example runs
``viscobeam sweep``) and the nodes' parameter tables.  docs/testing.md, "Generated documents".
"""
