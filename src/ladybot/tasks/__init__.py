"""Tasks: the Task protocol and registry, the table-top and hand tasks."""
