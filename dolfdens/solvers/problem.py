from dolfdens.solvers.explicit import PrescribedMotion  # noqa
