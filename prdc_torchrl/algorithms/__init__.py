r"""How each algorithm is assembled from its networks, loss and optimisation stepper.

One module per algorithm, each with the three factories its Hydra configs name
(:mod:`prdc_torchrl.config`): ``make_networks(obs_dim, act_dim, normalizer, **network)``
returns a dict of modules, ``make_loss(networks, replay_buffer, normalizer, action_spec, **loss)``
the TorchRL loss (``action_spec``, the evaluation env's, bounds the actions of the losses
that bound them: the TD3 family's, SPOT's, DOGE's and AWAC's; without it, the box
:math:`[-1, 1]` of every task here), ``make_stepper(loss, **optim)`` the optimisation stepper.
:mod:`.common` holds the dataset and trainer factories every algorithm shares. The
factories forward their keywords and hold no defaults of their own: the defaults
are the constructors', mirrored by the configs.
"""
