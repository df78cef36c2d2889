//! Adam (β = 0.9, 0.999, ε = 1e-8), applied by hand to the dfdx gradients
//! of the flat parameter vectors.

/// Adam's moment estimates, one vector per parameter tensor, and its step count.
#[derive(Clone, Debug)]
pub(super) struct Adam {
    m: Vec<Vec<f64>>,
    v: Vec<Vec<f64>>,
    t: i32,
}

impl Adam {
    /// Zero moments for parameters of these shapes.
    pub(super) fn new(params: &[&Vec<f64>]) -> Self {
        Adam {
            m: params.iter().map(|p| vec![0.0; p.len()]).collect(),
            v: params.iter().map(|p| vec![0.0; p.len()]).collect(),
            t: 0,
        }
    }

    /// One step with learning rate `lr` on `params` (in the order of `new`).
    pub(super) fn step(&mut self, params: Vec<&mut Vec<f64>>, grads: &[Vec<f64>], lr: f64) {
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8);
        self.t += 1;
        let c1 = 1.0 - b1.powi(self.t);
        let c2 = 1.0 - b2.powi(self.t);
        for (((p, g), mk), vk) in params
            .into_iter()
            .zip(grads)
            .zip(self.m.iter_mut())
            .zip(self.v.iter_mut())
        {
            for j in 0..p.len() {
                mk[j] = b1 * mk[j] + (1.0 - b1) * g[j];
                vk[j] = b2 * vk[j] + (1.0 - b2) * g[j] * g[j];
                p[j] -= lr * (mk[j] / c1) / ((vk[j] / c2).sqrt() + eps);
            }
        }
    }
}
