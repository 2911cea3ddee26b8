"""Windows: past poses made relative, look-ahead targets, the task-neutral batch."""
