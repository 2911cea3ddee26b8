"""Train: configs and profiles, the language table, the resumable loop, run folders."""
