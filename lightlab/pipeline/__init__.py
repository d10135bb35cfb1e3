"""Orchestration: work units (one BOP scene each), workers, shards, resume, progress."""
