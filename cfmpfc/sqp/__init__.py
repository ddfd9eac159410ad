"""Numerical engines that know nothing about robots: QP adapters, MIQP, ADMM, SQP, codegen."""
