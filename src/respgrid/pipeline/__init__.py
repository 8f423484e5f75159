"""Builds above the readers: resumable builds in chunks (checkpoints) and fleets on Dask."""
