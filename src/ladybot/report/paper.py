"""The paper's reported figures, used only as the reference column beside ours.

Cells are ``(success, pose_error)`` for Tables 2, 4 and 7 (pose error in the paper's unit:
metres; Table 7's "m" is discussed in the README), and ``(success, wrong_pick, fail_pick)``
for Tables 3 and 5. Column ids match ``instruction_id`` in our outputs.
"""

from __future__ import annotations

COLUMNS = ("canonical", "NI1", "NI2", "NI3", "NI4")

TABLE2 = {  # LaDyBot trained with the instruction bag
    "linear": {"canonical": (0.9583, 0.0429), "NI1": (0.9578, 0.0453), "NI2": (0.9351, 0.0501),
               "NI3": (0.9221, 0.0541), "NI4": (0.9065, 0.0607)},
    "circular": {"canonical": (0.9659, 0.0386), "NI1": (0.4565, 0.0953), "NI2": (0.9336, 0.0475),
                 "NI3": (0.3804, 0.1040), "NI4": (0.2122, 0.1155)},
}

TABLE4 = {  # trained without the instruction bag (canonical only)
    "linear": {"canonical": (0.9628, 0.0422), "NI1": (0.5152, 0.1437), "NI2": (0.5486, 0.1345),
               "NI3": (0.8049, 0.0871), "NI4": (0.8384, 0.0842)},
    "circular": {"canonical": (0.9624, 0.0375), "NI1": (0.4757, 0.0847), "NI2": (0.9161, 0.0488),
                 "NI3": (0.2370, 0.1190), "NI4": (0.4470, 0.0967)},
}

GRASP_COLUMNS = ("gt", "none", "low", "high", "NI1", "NI2", "NI3", "NI4")

TABLE3 = {  # grasping, bag model: GT poses, LB, LB + low noise, LB + high noise, LB + NI i
    "linear": {"gt": (1.0, 0.0, 0.0), "none": (0.9, 0.0, 0.1), "low": (0.9, 0.1, 0.0), "high": (0.9, 0.1, 0.0),
               "NI1": (1.0, 0.0, 0.0), "NI2": (0.9, 0.0, 0.1), "NI3": (1.0, 0.0, 0.0), "NI4": (1.0, 0.0, 0.0)},
    "circular": {"gt": (1.0, 0.0, 0.0), "none": (1.0, 0.0, 0.0), "low": (1.0, 0.0, 0.0), "high": (1.0, 0.0, 0.0),
                 "NI1": (0.9, 0.1, 0.0), "NI2": (1.0, 0.0, 0.0), "NI3": (0.5, 0.3, 0.2), "NI4": (0.3, 0.7, 0.0)},
}

TABLE5 = {  # grasping, no-bag model (no GT column in the paper)
    "linear": {"none": (0.9, 0.1, 0.0), "low": (1.0, 0.0, 0.0), "high": (0.8, 0.0, 0.2),
               "NI1": (0.3, 0.4, 0.3), "NI2": (0.2, 0.8, 0.0), "NI3": (0.7, 0.0, 0.3), "NI4": (0.6, 0.3, 0.1)},
    "circular": {"none": (0.9, 0.0, 0.1), "low": (1.0, 0.0, 0.0), "high": (0.9, 0.0, 0.1),
                 "NI1": (0.1, 0.3, 0.6), "NI2": (1.0, 0.0, 0.0), "NI3": (0.0, 0.6, 0.4), "NI4": (0.2, 0.4, 0.4)},
}

TABLE7 = {  # hand actions: recognition / pose error ("m" in the paper; see README)
    "bag": {"canonical": (1.0000, 0.4437), "noncanonical": (0.9609, 0.4660)},
    "no-bag": {"canonical": (1.0000, 0.4446), "noncanonical": (0.7204, 0.5775)},
    "no-language": {"canonical": (0.9476, 0.4403)},
}
