"""Monte Carlo sweeps of lockstep runs, on a local pool or Dask, and their plots."""
