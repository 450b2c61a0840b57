"""The robust sequential Kalman update shared by both levels (influence functions, covariance
forms, scalar update)."""
