"""The experiments: batch jobs that measure how well growbw works, each runnable on its own.

| module         | measures (run with `python -m stages.experiments.<module>`)            |
|----------------|------------------------------------------------------------------------|
| `paper`        | the paper's Table 1 on koenig96 (`make paper`), from `table1`            |
| `matrix`       | every example building x sensor x container, simulated, learned, scored (`make matrix`) |
| `localization` | how much the learned model helps localisation on held-out logs (`make localization`) |
| `bigbuilding`  | a generated building of 100 corridors, simulated and learned            |

`table1` is the library of the paper's experiment (extended Baum-Welch [2, 14] against
GROW-BW on traces sampled from the true model), also used by `stages.bench`.
"""

from __future__ import annotations

__all__: list[str] = []
