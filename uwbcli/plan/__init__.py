"""plan: where to put anchors before installing them (`uwb plan`). The position bound over a room
(``maps.py``, bench's CRLB), what-if changes and a greedy suggestion; the heat map (``plot.py``). See
docs/survey.md."""
