"""What the server, the dashboard and the workers share: settings, the database and its models, the
queue (episodes and jobs, leases, attempts, results) and the blob store. The system of record.

It imports nothing of `server`, `web` or `worker` (tests/test_layout.py keeps that true)."""
