"""Grey-box identification of the twin from a recorded run: the run's data and checks
(:mod:`.data`), the output-error fit (:mod:`.fit`) and its report (:mod:`.report`).  Above
``io`` and ``sim`` (it reads runs and re-simulates them), below ``cli``; ROS-free.
Guide: docs/identification.md.
"""
