"""RL baselines with stable-baselines3: training on the Gymnasium view, and saved models as policies.

Modules: :mod:`~agents.rl.policy` (a saved model driving a car), :mod:`~agents.rl.model_file` (checked,
safe loading), :mod:`~agents.rl.features` (the input layer), :mod:`~agents.rl.training_env` (the training
reward), :mod:`~agents.rl.settings`, :mod:`~agents.rl.warm_start` and :mod:`~agents.rl.training`. Driving
a saved model imports none of the training modules.

Training (``roundabout train-rl``, :func:`~agents.rl.training.train`) drives car_0 of
``roundabout_env/Roundabout-v0`` against an opponent policy (default "mixed", the paper's
random-type level-k driver), through SB3's ``make_vec_env`` (a ``SubprocVecEnv`` of worker processes
when ``n_envs > 1``), with torch held to one thread per process, a progress bar, checkpoints, and an
evaluation callback that logs the success rate (the paper's definition: ``info["outcome"] ==
"success"``) on the same encounters at every evaluation
(:class:`~agents.rl.training.SameEncountersEval`). With ``--env traffic`` it drives the ego of
``roundabout_env/RoundaboutTraffic-v0`` among the cars of a driver mix instead (SB3's vector envs,
no warm start), its success the ego reaching its objective (``info["result"] == "objective"``), on
the same traffic runs at every evaluation; the model records the arrivals it was trained among
(``model.roundabout["env"]``, ``["arrivals"]``), and a traffic model is refused on an encounter's
car and an encounter model in the traffic view (:mod:`~agents.rl.policy`).

Two things are added for training only, and both travel with the saved model:

* **Input layer.** The network's first layer is :class:`~agents.rl.features.RoundaboutFeatures` (no
  trainable weights): each of the 25 observation values (25 + 14·(K − 1) in the traffic view) divided
  by the bound of the env's Box (±46 m positions become ±1), and 9 values computed from the first 25
  in the car's own frame (where the route reference point, the island centre and the other or
  nearest car are, ahead and to the left). It is part of the saved network, so a saved model takes
  the env's raw observations.
* **Training reward** (:class:`~agents.rl.training_env.TrainingReward`, a wrapper; the env is
  unchanged): the paper's stage reward with the level of φ3 replaced by its change, a bonus at
  the objective and a penalty for car_0's episode ending any other way, times 0.01; the formula,
  its reasons and its scale are in :mod:`roundabout_env.training_reward` (the parallel env gives
  the same reward per car with ``reward="training"``). SB3's ``Monitor`` wraps this wrapper, so
  ``rollout/ep_rew_mean`` and the evaluations are returns of the training reward.

**Warm start** (optional, ``--demo-episodes N``): trained from scratch for a few minutes, PPO and
DQN find the cheap ways out (braking to a stop, leaving the road) and reach no objective: on this
tight road even a hand-written pursuit controller leaves the road in most encounters. With a warm
start, the network first imitates a teacher (default level-1) on N of its episodes, then for
``--dagger-rounds`` rounds drives itself while the teacher labels the states it visits (DAgger),
and is trained on all labels so far (PPO: cross-entropy for the actor, the discounted training
returns for the critic; DQN: one-step TD plus a DQfD large-margin loss, and the transitions then
seed the replay buffer). RL then trains on the training reward as above.

A saved model becomes a policy with ``agents.make_policy("sb3", path=FILE)``; ``"ppo"`` and
``"dqn"`` are the shipped models (``agents/models/ppo_mixed.zip``, ``dqn_mixed.zip``), trained by
the commands in the README.

:mod:`~agents.rl.settings` and :mod:`~agents.rl.model_file` import neither stable-baselines3 nor
torch until a model is loaded (:func:`~agents.rl.model_file.import_sb3` names the missing extra),
so that ``roundabout train-rl --help`` needs neither; torch is held to one thread where a model is
loaded or trained.
"""
