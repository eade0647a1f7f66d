//! Small models for the unit tests (core cannot depend on sac-models).

use crate::model::{Location, Matrix, Model, Vector};

/// A mass bouncing on z = 0 with restitution `e`, pushed by u (as sac-models'
/// bouncing mass).
#[derive(Clone, Copy)]
pub struct Bounce(pub f64);

impl Model<2, 1> for Bounce {
    const HYBRID: bool = true;
    fn affine(&self, _t: f64, _q: Location, x: &Vector<2>) -> (Vector<2>, Matrix<2, 1>) {
        (Vector::<2>::new(x[1], -9.81), Matrix::<2, 1>::new(0.0, 1.0))
    }
    fn jacobian(&self, _t: f64, _q: Location, _x: &Vector<2>, _u: &Vector<1>) -> Matrix<2, 2> {
        Matrix::<2, 2>::new(0.0, 1.0, 0.0, 0.0)
    }
    fn state_names(&self) -> [&'static str; 2] {
        ["z", "z_dot"]
    }
    fn control_names(&self) -> [&'static str; 1] {
        ["u"]
    }
    fn guard_count(&self, _q: Location) -> usize {
        1
    }
    fn guard(&self, _t: f64, _q: Location, _k: usize, x: &Vector<2>) -> f64 {
        x[0]
    }
    fn guard_gradient(&self, _t: f64, _q: Location, _k: usize, _x: &Vector<2>) -> Vector<2> {
        Vector::<2>::new(1.0, 0.0)
    }
    fn reset(&self, _t: f64, q: Location, _k: usize, x: &Vector<2>) -> (Location, Vector<2>) {
        (q, Vector::<2>::new(x[0], -self.0 * x[1]))
    }
}

/// A damped pendulum driven by a torque too weak to lift it in one go:
/// θ̈ = −10 sin θ − 0.1 θ̇ + u (θ = 0 hangs down).
#[derive(Clone, Copy)]
pub struct Pendulum;

impl Model<2, 1> for Pendulum {
    fn affine(&self, _t: f64, _q: Location, x: &Vector<2>) -> (Vector<2>, Matrix<2, 1>) {
        (
            Vector::<2>::new(x[1], -10.0 * x[0].sin() - 0.1 * x[1]),
            Matrix::<2, 1>::new(0.0, 1.0),
        )
    }
    fn jacobian(&self, _t: f64, _q: Location, x: &Vector<2>, _u: &Vector<1>) -> Matrix<2, 2> {
        Matrix::<2, 2>::new(0.0, 1.0, -10.0 * x[0].cos(), -0.1)
    }
    fn state_names(&self) -> [&'static str; 2] {
        ["theta", "theta_dot"]
    }
    fn control_names(&self) -> [&'static str; 1] {
        ["tau"]
    }
    fn angles(&self) -> [bool; 2] {
        [true, false]
    }
}
