"""One simulation from parameters to a results folder: the Simulation and its time loop, the history
schema, the results contract (history.csv, fields.bp, summary.json), checkpoints, events, pictures,
snapshots and progress.

Imports only schemes, mechanics and the bottom modules."""
