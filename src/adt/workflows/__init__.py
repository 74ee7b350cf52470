"""adt.workflows: orchestration across packages. Training with registration, retraining for a
site with its gate, the demo; later the fleet jobs and the executor seam.

Nothing below ``workflows`` imports it; ``cli`` calls one function here per command.
"""
