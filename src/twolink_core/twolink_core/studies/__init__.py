"""Many runs at once: sweeps, mismatch and Monte Carlo studies (:mod:`.study`), their Dask
cluster (:mod:`.cluster`) and gain tuning over Monte Carlo plants (:mod:`.tuning`). May
import sim and everything below it."""
