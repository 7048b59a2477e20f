"""An EnergyProblem that counts its evaluations with and without the gradient (solver tests)."""

from refm_opt.energy.problem import EnergyProblem


class CountingProblem(EnergyProblem):
    """``counts[need_gradient]``: how many evaluations asked for the gradient (True) or the value only (False);
    ``follows``: how many value-only evaluations said a gradient may follow at their rotations."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.counts = {True: 0, False: 0}
        self.follows = 0

    def evaluate(self, rotations, need_gradient=True, gradient_follows=True):
        self.counts[need_gradient] += 1
        self.follows += (not need_gradient) and gradient_follows
        return super().evaluate(rotations, need_gradient, gradient_follows)
