"""The learners: multi-agent A3C with one shared network, with the map (VMA3C) or without (A3C).

``agents.sync.SyncTrainer`` (batched, reproducible) and ``agents.async_.AsyncTrainer``
(Hogwild processes) train an ``agents.network.ActorCritic`` on the Milk Factory vector env
with the loss of ``agents.loss``; ``agents.evaluate`` is the paper's evaluation protocol.
"""
