"""Tasks: the Task protocol and registry, the table-top and hand tasks.

``TASKS`` maps a name to a task object; the CLI, the pipeline and the report go through it.
"""

from ladybot.tasks import grounded  # noqa: F401  (the table-top task's grounded variant)
from ladybot.tasks.base import TASKS, Fold, FoldEval, Task, TaskBase, get_task, register_task
from ladybot.tasks.hands import HandsTask
from ladybot.tasks.tabletop import TabletopTask

register_task(TabletopTask())
register_task(HandsTask())

__all__ = ["TASKS", "Fold", "FoldEval", "Task", "TaskBase", "get_task", "register_task"]
