"""quadopt: quadrotor models, C export and optimal control from one CasADi model."""
