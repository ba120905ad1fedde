"""The actuator model: parameters (Table 3), controller (Eq. 53), valve (Eqs. 2, 13) and closed-loop kernels (Eqs. 11, 52)."""
