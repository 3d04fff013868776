//! System identification: SRIVC transfer-function estimation with noise-robust intervals, valve-compensation fit, the model file.
