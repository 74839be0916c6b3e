"""What the planar and the spherical family share: turning joints and 4-component images.

- :mod:`~solver.chains.rotary.dprime`: ``d'`` of eq. (16), in numpy and compiled;
- :mod:`~solver.chains.rotary.exact`: an RR dyad's exact nearest points (no grid);
- :mod:`~solver.chains.rotary.exact_kernels`: the same, with the nested objective, compiled;
- :mod:`~solver.chains.rotary.loop_kernels`: the 4R's inner problem, compiled;
- :mod:`~solver.chains.rotary.burmester`: exact five-location synthesis (the seeds).
"""

__all__: list[str] = []  # its modules are imported by name; the package itself exports nothing
