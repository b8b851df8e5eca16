"""Workflows over the library and the selector: library evaluation, mirror checks, push
training, the zoo's add and retrain, the scene check. (The imitation baselines and the
closed-loop evaluation, in ``vbes.baselines`` and ``vbes.evaluation``, sit in this layer too.)"""
