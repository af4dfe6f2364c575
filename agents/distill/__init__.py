"""Making the explicit controller (``roundabout distill``): exact labels, data sets, DAgger,
training and the agreement measure. The controller itself, at run time, is :mod:`agents.explicit`."""
