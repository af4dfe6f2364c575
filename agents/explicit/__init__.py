"""The explicit (distilled neural-network) adaptive controller of Tian et al. (CDC 2018), sec. IV-B.

Three networks replace the online tree searches of :class:`agents.drivers.adaptive.AdaptivePolicy`:
NN_A (X, η) → γ_ego*, NN_B X → ζ (is the state critical), NN_C (X, γ_opp) → η.
This package is the controller at run time:

* :mod:`.features`  the traffic state X as a feature vector (canonical, ego-centric tokens);
* :mod:`.nets`      the networks (paper: 2 conv + 6 FC; or an MLP), their forward pass (numpy, torch);
* :mod:`.model_file` the saved weights file and its checks;
* :mod:`.policy`    :class:`ExplicitPolicy`, ``make_policy("explicit")`` (alias ``"distilled"``).

Making the weights (exact labels, data sets, DAgger, training, agreement) is :mod:`agents.distill`.
Importing this package imports neither torch nor the training code; the command line is
``roundabout distill {dataset,dagger,train,agreement,build}``.
"""

from agents.explicit.model_file import DEFAULT_MODEL_PATH, ExplicitModelError, load_model

__all__ = ["DEFAULT_MODEL_PATH", "ExplicitModelError", "ExplicitPolicy", "load_model"]


def __getattr__(name):
    if name == "ExplicitPolicy":
        from agents.explicit.policy import ExplicitPolicy

        return ExplicitPolicy
    raise AttributeError(name)
