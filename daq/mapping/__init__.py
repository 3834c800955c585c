"""See-through obstacle mapping from RSSI between robot pairs: ỹ = Ψα + w, α in dB/m per cell.

`grid` (Grid), `raymodel` (exact Siddon lengths, CSR), `pathloss_removal` (table → ỹ),
solvers (`tv` with its stopping `certificate`, `bcs` with the `evidence` fit and the
`correlation` prior, `wavelet`, `greedy`, `fourier`, `tikhonov`), laser grids (`occupancy`,
`integrated`), `adaptive` selection, `metrics`, `quality` (indicators without the truth),
`geometry` and `studies`; `reconstruct` is the one interface from a measurement table to a
`MapResult`.
"""

from daq.mapping.grid import Grid
from daq.mapping.raymodel import ray_matrix
from daq.mapping.reconstruct import MapResult, load_map_result, reconstruct

__all__ = ["Grid", "MapResult", "load_map_result", "ray_matrix", "reconstruct"]
