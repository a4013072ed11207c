"""The estimator study: our filters against peers and an oracle on many motions and seeds."""
