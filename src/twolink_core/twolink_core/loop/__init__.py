"""The loop's arithmetic, written once (:mod:`.kernel`: every formula the plant, the
controller, the encoder and the bridge compute, compiled by numba for the batch) and the
names of its configuration choices (:mod:`.codes`). Imports nothing else of the core:
every other room computes through it."""
