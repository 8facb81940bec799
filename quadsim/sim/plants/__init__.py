"""Plants behind one interface (:class:`quadsim.sim.plants.base.Plant`): MuJoCo and the paper's model."""
