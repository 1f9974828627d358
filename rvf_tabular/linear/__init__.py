"""Linear policy evaluation on CartPole (the paper's appendix "Policy Evaluation").

Modules:

* ``cartpole``: the fixed stochastic policy, gymnasium's NumPy-vectorised CartPole driven from our
  own states, transition streams for many samples at once, on-policy states and the vectorised
  Monte Carlo ground truth;
* ``features``: Fourier basis (default), tile coding and frozen-MLP ("pretrained network") features;
* ``mlp``: the small NumPy MLP with manual backprop and Adam behind the frozen-MLP features;
* ``stream``: ``TransitionStream`` (a batch of transition streams) and the tabular adapter;
* ``rtd_linear``: RTD(0) with linear V and beta (Algorithm 1, Eq. (trace)) and the RVF recursion;
* ``learners``: the stream driver that runs TD(0), online TD(lambda), true online TD(lambda) and
  RTD(0) over a ``TransitionStream`` in lock-step and records weights at checkpoints;
* ``metrics``: RMSVE of V on the ground-truth states and of V^beta along their trajectories.
"""
