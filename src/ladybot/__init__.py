"""LaDyBot: learning language-guided dynamics.

Data flow, one module per stage:
simulate (``trajectories``, ``episodes``) -> windows (``windows``) -> encode words
(``instructions``, ``encoders``) -> train (``model``, ``train``) -> predict (``predict``)
-> control (``controller``, ``scene``, ``grasp``) -> evaluate (``evaluate``) -> report (``report``).
"""

__version__ = "0.1.0"
