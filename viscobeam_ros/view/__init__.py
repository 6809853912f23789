"""``viscobeam view``'s ROS-free and browser-free part: :mod:`.live` (the drawn link, the
plots' histories, the frames and the controls the page and the ROS node share).  It sits
below ``viz`` and ``ros`` (.importlinter), which both use it; docs/view.md."""
