"""The agent side of the tasks: one package per task (its role automaton, flows, guards).

Each task's package has ``NAME`` and ``build()``, and is registered with its binding in
``rolecast.tasks.registry``; a robot's ``EngineSpec`` names the package, so a robot process
imports only its own task.
"""
