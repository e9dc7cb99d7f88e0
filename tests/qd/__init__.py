"""Tests of rfqd_jax.qd."""
