//! Estimators of the object-based memory (OBM-Net, its learned and classical baselines), their
//! training, metrics and evaluation. Built in the OBM-Net issue; empty until then.
