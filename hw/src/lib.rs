//! The hardware backend: the UTM-30LX over SCIP 2.0 and the motor controller.
