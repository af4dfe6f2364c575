"""Sub-commands of the ``roundabout`` CLI, one module each, each with ``register(subparsers)``.
Modules import heavy dependencies (torch, ray, imageio) inside their functions, so that
``roundabout --help`` stays fast."""
