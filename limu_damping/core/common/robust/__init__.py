"""The robust sequential Kalman update shared by both levels: influence functions, covariance forms and
the scalar update."""
