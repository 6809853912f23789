"""Figures: :mod:`.spec` describes what to draw (no matplotlib), :mod:`.render` draws it
(the only module importing matplotlib), :mod:`.runs` builds the figures of recorded runs."""
