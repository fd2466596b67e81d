"""Layer 6, campaigns: Monte Carlo sweeps of the networked loop (or a physics engine) on Dask, and
a falsifier that searches the admissible signals for the worst ||z||_2 / ||w||_2.

spec.py      campaign specs (TOML ``lpvctrl-campaign/1``), validated; sweep axes and scenarios
tasks.py     engines: pure task functions of (scenario, seed) returning metrics; the registry
store.py     the results store (xarray Dataset over the sweep axes in zarr), batched, resumable
runner.py    Dask orchestration (LocalCluster or a scheduler address), progress, Ctrl-C
report.py    histograms against the certified gamma, worst scenarios with replay commands
falsify.py   worst-case search (CMA-ES on Dask) beside the certificate and the frozen H-inf peak

Dask, xarray, zarr and cma are the optional extra ``campaign``; nothing here imports them at
module level.
"""
