"""Scale-out on Ray (the optional ``ray`` extra): distributed evaluation, multi-seed sweeps on Ray
Tune and distributed collection. Nothing here is imported by ``import robo_asym``; each module
imports ray only when it is used, and says how to install it when it is missing."""
