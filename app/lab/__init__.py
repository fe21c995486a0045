"""A lab's results in PostgreSQL: each bench replicates its SQLite store to one lab
database (``[lab] database_url``); SQLite stays the bench's own store and the engine
never waits on the network.

- ``app.lab.settings``: the ``[lab]`` config section and the password.
- ``app.lab.schema``: the lab database's tables and migrations.
- ``app.lab.pg``: the one module that imports psycopg (connect, errors).
- ``app.lab.outbox``: the bench side: the outbox the store's triggers fill, read in
  batches, acknowledged after the lab committed them.
- ``app.lab.ship``: one batch from the outbox to the lab (idempotent upserts).
- ``app.lab.shipper``: the background thread of the engine process that ships.
- ``app.lab.queries``: the lab's history, a run for its report, the CSV export.
- ``app.lab.verify``: the lab against a bench's store, row for row.

docs/lab.md says how it works and what it guarantees.
"""
