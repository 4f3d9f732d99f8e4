"""The scene library and the simulated robot tasks.

One library serves both the synthetic human demonstrations (`embodiswap.storage.sources.synthetic`)
and the closed-loop robot tasks (`embodiswap.robots.sim.tasks`): the same object kinds, sizes and
randomisation, so a policy meets at test time the scenes its training composites showed it.

- `scene`: table, room, lights, props, the PyBullet body builder and pose helpers.
- `actions`: the five scripted actions (open, close, pour, cut, place) as kinematic motions.
"""
