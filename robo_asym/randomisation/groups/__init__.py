"""The built-in randomisation groups, one module each; :mod:`robo_asym.randomisation.registry` lists them."""
