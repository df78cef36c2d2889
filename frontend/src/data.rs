//! Data sets: trajectories of the plant under random inputs.

/// One trajectory: `states[k+1] = h(states[k], inputs[k])`.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// States `x_0..x_H` (H+1 rows of n values).
    pub states: Vec<Vec<f64>>,
    /// Inputs `u_0..u_{H-1}` (H rows of m values).
    pub inputs: Vec<Vec<f64>>,
}

/// Many trajectories; pairs `(x_k, u_k, x_{k+1})` are formed only inside one trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    /// State dimension n.
    pub n: usize,
    /// Input dimension m.
    pub m: usize,
    /// The trajectories.
    pub trajectories: Vec<Trajectory>,
}
