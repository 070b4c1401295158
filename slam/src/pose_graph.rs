//! A sparse 2D pose graph over SE(2), the back end of Cartographer-style loop closure
//! (Hess et al. 2016, "Real-time loop closure in 2D LIDAR SLAM", §V).
//!
//! Nodes are scan poses in the world frame; edges are relative-pose constraints between two
//! nodes: sequential ones from the scan matcher, loop closures from a wide search. The graph is
//! optimised by Gauss–Newton on the normal equations, solved by a sparse Cholesky factorisation
//! ([`nalgebra_sparse::factorization::CscCholesky`]) of the block-sparse Hessian, with
//! Levenberg–Marquardt damping whenever a Gauss–Newton step fails to lower the cost. Each edge
//! may carry a [`RobustLoss`], applied by iteratively reweighted least squares (IRLS), so that one
//! false loop closure cannot wreck the map.
//!
//! # The error of an edge
//!
//! For an edge from node *i* (pose `X_i`) to node *j* (pose `X_j`) with measurement `Z` (the
//! pose of *j* in the frame of *i*), the error is the (x, y, θ) vector of the pose
//! `Z⁻¹ ∘ (X_i⁻¹ ∘ X_j)`, with θ in (−π, π] (Grisetti et al. 2010, "A tutorial on graph-based
//! SLAM", §IV-A, the convention g2o uses for SE(2)):
//!
//! ```text
//! e_xy = R_zᵀ (R_iᵀ (t_j − t_i) − t_z)
//! e_θ  = wrap(θ_j − θ_i − θ_z)
//! ```
//!
//! The information matrix Ω of an edge is over (x, y, θ) in the frame of the `from` node, the
//! frame in which a scan matcher reports its covariance. Since `e_xy` is expressed in the frame
//! of the measured pose `Z`, the squared Mahalanobis norm is `s = (M e)ᵀ Ω (M e)` with
//! `M = diag(R_z, 1)`: `M e` is the same residual rotated into the `from` frame. For an Ω that is
//! isotropic in x and y the rotation changes nothing.
//!
//! Poses are parametrised by their global (x, y, θ) and updated additively, for which the
//! Jacobians above are exact:
//!
//! ```text
//! ∂e/∂x_i = [ −R_zᵀR_iᵀ   R_zᵀ (∂R_iᵀ/∂θ_i)(t_j − t_i) ]     ∂e/∂x_j = [ R_zᵀR_iᵀ  0 ]
//!           [  0  0       −1                          ]               [ 0  0     1 ]
//! ```
//!
//! # The cost
//!
//! The cost minimised is `Σ ρ(s)` over the edges, with ρ the edge's [`RobustLoss`] (ρ(s) = s
//! without one, so the cost is then the usual χ²). IRLS weights each edge by `ρ′(s)` at the
//! current estimate, which makes the weighted Gauss–Newton gradient the gradient of the robust
//! cost; the weights are recomputed at every iteration.
//!
//! # The linear system
//!
//! Fixed nodes (node 0 by default: the gauge) are removed from the system, not held by a prior.
//! The Hessian is assembled directly into a compressed-sparse-column matrix of 3×3 blocks whose
//! pattern, and its symbolic factorisation, is computed once per [`PoseGraph::optimise`].
//! Unknowns are in natural (node) order, which is cheap for trajectory graphs: the fill-in of
//! each loop closure is bounded by the span of nodes it closes. Everything runs in index order
//! on one thread, so the same input gives bit-identical output.

use nalgebra_sparse::factorization::{CscCholesky, CscSymbolicCholesky};
use nalgebra_sparse::pattern::SparsityPattern;
use odoless_robot::Pose2;
use odoless_robot::nalgebra::{DMatrix, Matrix3, Vector3};

/// Levenberg–Marquardt λ used on the first failure of a plain Gauss–Newton step.
const LAMBDA_INITIAL: f64 = 1e-4;
/// Factor by which λ grows on each failure and shrinks on each success.
const LAMBDA_FACTOR: f64 = 10.0;
/// Below this λ the next step is plain Gauss–Newton again.
const LAMBDA_MIN: f64 = 1e-7;
/// How many damped retries one iteration makes before declaring the estimate stationary.
const MAX_DAMPING_TRIES: usize = 12;
/// Marquardt scaling clamps each diagonal entry of the Hessian into this range (as Ceres does),
/// so damping also regularises directions the edges leave unconstrained.
const DAMPING_DIAGONAL_RANGE: (f64, f64) = (1e-6, 1e32);
/// Relative asymmetry of an information matrix tolerated as rounding.
const INFORMATION_SYMMETRY_TOLERANCE: f64 = 1e-9;

/// What can go wrong when building or optimising a [`PoseGraph`]. Bad input is always reported
/// through one of these, never by a panic.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseGraphError {
    /// A node index does not name a node of the graph.
    #[error("node {node} does not exist: the graph has {node_count} nodes")]
    NodeOutOfRange {
        /// The offending index.
        node: usize,
        /// How many nodes the graph has.
        node_count: usize,
    },
    /// An edge index does not name an edge of the graph.
    #[error("edge {edge} does not exist: the graph has {edge_count} edges")]
    EdgeOutOfRange {
        /// The offending index.
        edge: usize,
        /// How many edges the graph has.
        edge_count: usize,
    },
    /// An edge joins a node to itself, which constrains nothing.
    #[error("edge from node {node} to itself")]
    SelfLoop {
        /// The node at both ends.
        node: usize,
    },
    /// An edge's measurement has a NaN or infinite component.
    #[error("edge {from} → {to}: measurement is not finite")]
    NonFiniteMeasurement {
        /// The edge's `from` node.
        from: usize,
        /// The edge's `to` node.
        to: usize,
    },
    /// An edge's information matrix is not finite, not symmetric or not positive semidefinite.
    #[error("edge {from} → {to}: information matrix {reason}")]
    InvalidInformation {
        /// The edge's `from` node.
        from: usize,
        /// The edge's `to` node.
        to: usize,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// A robust loss's parameter is not a finite positive number.
    #[error("edge {from} → {to}: robust loss {reason}")]
    InvalidLoss {
        /// The edge's `from` node.
        from: usize,
        /// The edge's `to` node.
        to: usize,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// A node's pose has a NaN or infinite component.
    #[error("node {node}: pose is not finite")]
    NonFiniteNode {
        /// The offending node.
        node: usize,
    },
    /// A parameter of [`PoseGraphParams`] is out of its allowed range.
    #[error("pose_graph.{field}: {reason}")]
    InvalidParam {
        /// The offending field of [`PoseGraphParams`].
        field: &'static str,
        /// Why it was rejected.
        reason: &'static str,
    },
    /// The graph has no nodes, so there is nothing to optimise.
    #[error("the pose graph has no nodes")]
    EmptyGraph,
    /// A connected group of free nodes is not tied to any fixed node, so its position and
    /// heading are undetermined (the gauge is free).
    #[error("node {node} is in a connected component with no fixed node")]
    Unanchored {
        /// The lowest-numbered node of that component.
        node: usize,
    },
    /// The normal equations could not be factorised even with the largest damping.
    #[error("iteration {iteration}: the Hessian is not positive definite even with damping")]
    NotPositiveDefinite {
        /// The (1-based) iteration at which the solver gave up.
        iteration: usize,
    },
    /// The sparse solver rejected the Hessian's sparsity pattern (an internal inconsistency).
    #[error("sparse solver rejected the Hessian's pattern: {0}")]
    InvalidSparsity(String),
}

/// A robust loss ρ on an edge's squared Mahalanobis residual `s = eᵀΩe`. Its parameters are in
/// units of the Mahalanobis norm `r = √s` (standard deviations): residuals well below them count
/// as in plain least squares, residuals well above them are discounted.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum RobustLoss {
    /// Plain least squares, ρ(s) = s: every edge fully trusted.
    #[default]
    None,
    /// Huber: ρ(s) = s while `r ≤ delta`, `2·delta·r − delta²` beyond. Convex, so an outlier
    /// keeps a bounded pull on the estimate; IRLS weight `min(1, delta / r)`.
    Huber {
        /// The Mahalanobis norm at which the loss turns from quadratic to linear, > 0.
        delta: f64,
    },
    /// Cauchy (Lorentzian): ρ(s) = `c²·ln(1 + s / c²)`. Not convex: the pull of an outlier fades
    /// as it grows, so a gross outlier is all but ignored; IRLS weight `1 / (1 + s / c²)`.
    Cauchy {
        /// The Mahalanobis norm at which the weight has fallen to one half, > 0.
        c: f64,
    },
}

impl RobustLoss {
    /// ρ(s) for a squared Mahalanobis residual `s ≥ 0`.
    pub fn cost(&self, s: f64) -> f64 {
        match *self {
            RobustLoss::None => s,
            RobustLoss::Huber { delta } => {
                let r = s.sqrt();
                if r <= delta {
                    s
                } else {
                    2.0 * delta * r - delta * delta
                }
            }
            RobustLoss::Cauchy { c } => {
                let c2 = c * c;
                c2 * (s / c2).ln_1p()
            }
        }
    }

    /// The IRLS weight ρ′(s) in (0, 1] for a squared Mahalanobis residual `s ≥ 0`: 1 is fully
    /// trusted, near 0 is rejected as an outlier.
    pub fn weight(&self, s: f64) -> f64 {
        match *self {
            RobustLoss::None => 1.0,
            RobustLoss::Huber { delta } => {
                let r = s.sqrt();
                if r <= delta { 1.0 } else { delta / r }
            }
            RobustLoss::Cauchy { c } => 1.0 / (1.0 + s / (c * c)),
        }
    }

    /// Why the loss's parameter is unusable, if it is.
    fn problem(&self) -> Option<&'static str> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        match *self {
            RobustLoss::None => None,
            RobustLoss::Huber { delta } => {
                (!ok(delta)).then_some("Huber delta must be finite and > 0")
            }
            RobustLoss::Cauchy { c } => (!ok(c)).then_some("Cauchy c must be finite and > 0"),
        }
    }
}

/// A relative-pose constraint between two nodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// The node whose frame the measurement is expressed in.
    pub from: usize,
    /// The node whose pose is measured.
    pub to: usize,
    /// The pose of `to` in the frame of `from` (metres, radians).
    pub measurement: Pose2,
    /// Ω, the inverse covariance of the measurement over (x, y, θ) in `from`'s frame, in
    /// 1/m², 1/(m·rad) and 1/rad². Symmetric positive semidefinite.
    pub information: Matrix3<f64>,
    /// How the edge's residual is discounted when it is large.
    pub loss: RobustLoss,
}

impl Edge {
    /// An edge with plain least-squares loss.
    pub fn new(from: usize, to: usize, measurement: Pose2, information: Matrix3<f64>) -> Self {
        Self {
            from,
            to,
            measurement,
            information,
            loss: RobustLoss::None,
        }
    }

    /// The same edge with `loss` instead.
    pub fn with_loss(self, loss: RobustLoss) -> Self {
        Self { loss, ..self }
    }

    /// A diagonal information matrix from independent standard deviations in x and y (metres)
    /// and θ (radians).
    pub fn diagonal_information(
        sigma_x_m: f64,
        sigma_y_m: f64,
        sigma_theta_rad: f64,
    ) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::new(
            1.0 / (sigma_x_m * sigma_x_m),
            1.0 / (sigma_y_m * sigma_y_m),
            1.0 / (sigma_theta_rad * sigma_theta_rad),
        ))
    }

    /// Checks everything about the edge that does not depend on the graph.
    fn validate(&self) -> Result<(), PoseGraphError> {
        let (from, to) = (self.from, self.to);
        if from == to {
            return Err(PoseGraphError::SelfLoop { node: from });
        }
        if !pose_is_finite(&self.measurement) {
            return Err(PoseGraphError::NonFiniteMeasurement { from, to });
        }
        if let Some(reason) = information_problem(&self.information) {
            return Err(PoseGraphError::InvalidInformation { from, to, reason });
        }
        if let Some(reason) = self.loss.problem() {
            return Err(PoseGraphError::InvalidLoss { from, to, reason });
        }
        Ok(())
    }

    /// Ω re-expressed for the error vector of [`PoseGraph::edge_residual`], whose translation is
    /// in the measured pose's frame: `Mᵀ Ω M` with `M = diag(R_z, 1)`.
    fn error_information(&self) -> Matrix3<f64> {
        let (s, c) = self.measurement.theta().sin_cos();
        let m = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        m.transpose() * self.information * m
    }
}

/// When to stop optimising.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseGraphParams {
    /// The most Gauss–Newton iterations (linearisations) to run.
    pub max_iterations: usize,
    /// Stop once an iteration changes the cost by less than this fraction of it.
    pub tolerance: f64,
}

impl Default for PoseGraphParams {
    fn default() -> Self {
        Self {
            max_iterations: 20,
            tolerance: 1e-6,
        }
    }
}

/// What one [`PoseGraph::optimise`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimiseReport {
    /// Gauss–Newton iterations (linearisations) run.
    pub iterations: usize,
    /// The robust cost `Σ ρ(eᵀΩe)` before optimising (χ² for edges without a robust loss).
    pub initial_cost: f64,
    /// The robust cost after optimising.
    pub final_cost: f64,
    /// The IRLS weight ρ′(s) of each edge at the final estimate, in edge order: 1 is fully
    /// trusted, near 0 is rejected as an outlier.
    pub edge_weights: Vec<f64>,
    /// Whether the relative change of the cost fell below the tolerance (or no step could lower
    /// it any further) before the iteration limit.
    pub converged: bool,
}

/// A 2D pose graph: poses of scans (nodes) joined by relative-pose constraints (edges).
#[derive(Debug, Clone, Default)]
pub struct PoseGraph {
    nodes: Vec<Pose2>,
    fixed: Vec<bool>,
    edges: Vec<Edge>,
}

impl PoseGraph {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a node at `pose` (the initial estimate) and returns its index. The first node is
    /// fixed (it holds the gauge); later ones are free. A non-finite pose is accepted here and
    /// reported by [`PoseGraph::optimise`].
    pub fn add_node(&mut self, pose: Pose2) -> usize {
        let fixed = self.nodes.is_empty();
        self.nodes.push(pose);
        self.fixed.push(fixed);
        self.nodes.len() - 1
    }

    /// Adds an edge and returns its index, after checking that both nodes exist and differ,
    /// the measurement is finite, the information is finite, symmetric and positive
    /// semidefinite, and the loss's parameter is finite and positive.
    pub fn add_edge(&mut self, edge: Edge) -> Result<usize, PoseGraphError> {
        self.check_node(edge.from)?;
        self.check_node(edge.to)?;
        edge.validate()?;
        self.edges.push(edge);
        Ok(self.edges.len() - 1)
    }

    /// Fixes node `node` (it is held where it is) or frees it (it is optimised).
    pub fn set_fixed(&mut self, node: usize, fixed: bool) -> Result<(), PoseGraphError> {
        self.check_node(node)?;
        self.fixed[node] = fixed;
        Ok(())
    }

    /// Whether node `node` is fixed; `false` for a node that does not exist.
    pub fn is_fixed(&self, node: usize) -> bool {
        self.fixed.get(node).copied().unwrap_or(false)
    }

    /// The current pose estimates, in node order.
    pub fn nodes(&self) -> &[Pose2] {
        &self.nodes
    }

    /// The edges, in the order they were added.
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    /// Replaces node `i`'s pose estimate.
    pub fn set_node(&mut self, i: usize, pose: Pose2) -> Result<(), PoseGraphError> {
        self.check_node(i)?;
        if !pose_is_finite(&pose) {
            return Err(PoseGraphError::NonFiniteNode { node: i });
        }
        self.nodes[i] = pose;
        Ok(())
    }

    /// The error `(x_m, y_m, θ_rad)` of edge `e` at the current estimate: the (x, y, θ) of
    /// `Z⁻¹ ∘ (X_from⁻¹ ∘ X_to)`, θ in (−π, π], translation in the measured pose's frame.
    pub fn edge_residual(&self, e: usize) -> Result<[f64; 3], PoseGraphError> {
        let edge = self.check_edge(e)?;
        let r = error_vector(
            &self.nodes[edge.from],
            &self.nodes[edge.to],
            &edge.measurement,
        );
        Ok([r.x, r.y, r.z])
    }

    /// The Mahalanobis norm `√(eᵀΩe)` of edge `e` at the current estimate, in standard
    /// deviations: the quantity the robust losses' parameters are compared with.
    pub fn edge_mahalanobis(&self, e: usize) -> Result<f64, PoseGraphError> {
        let edge = self.check_edge(e)?;
        Ok(squared_mahalanobis(&self.nodes, edge).sqrt())
    }

    /// The robust cost `Σ ρ(eᵀΩe)` of the current estimate.
    pub fn cost(&self) -> f64 {
        total_cost(&self.nodes, &self.edges)
    }

    /// Optimises the free nodes' poses. Nodes with no edges are left where they are. The
    /// estimate is only ever replaced by one of lower cost, so on an error it is left as good as
    /// it was at the last completed iteration.
    pub fn optimise(&mut self, params: &PoseGraphParams) -> Result<OptimiseReport, PoseGraphError> {
        if !(params.tolerance.is_finite() && params.tolerance >= 0.0) {
            return Err(PoseGraphError::InvalidParam {
                field: "tolerance",
                reason: "must be finite and ≥ 0",
            });
        }
        if self.nodes.is_empty() {
            return Err(PoseGraphError::EmptyGraph);
        }
        if let Some(node) = self.nodes.iter().position(|p| !pose_is_finite(p)) {
            return Err(PoseGraphError::NonFiniteNode { node });
        }
        let system = System::new(self.nodes.len(), &self.fixed, &self.edges)?;

        let initial_cost = self.cost();
        let mut cost = initial_cost;
        let mut iterations = 0;
        let mut converged = system.dim() == 0 || cost <= 0.0;
        let mut lambda = 0.0;
        while !converged && iterations < params.max_iterations {
            iterations += 1;
            let (hessian, gradient) = system.assemble(&self.nodes, &self.edges);
            let mut accepted = false;
            let mut solved_any = false;
            for _ in 0..=MAX_DAMPING_TRIES {
                if let Some(step) = system.solve(&hessian, &gradient, lambda) {
                    solved_any = true;
                    let candidate = system.apply(&self.nodes, &step);
                    let candidate_cost = total_cost(&candidate, &self.edges);
                    let relative_decrease = (cost - candidate_cost) / cost;
                    if candidate_cost.is_finite() && candidate_cost < cost {
                        self.nodes = candidate;
                        cost = candidate_cost;
                        converged = relative_decrease < params.tolerance;
                        lambda = if lambda / LAMBDA_FACTOR < LAMBDA_MIN {
                            0.0
                        } else {
                            lambda / LAMBDA_FACTOR
                        };
                        accepted = true;
                        break;
                    }
                    if lambda == 0.0 && -relative_decrease < params.tolerance {
                        // The full Gauss–Newton step changes the cost by less than the tolerance:
                        // the estimate is at the minimum to within rounding.
                        converged = true;
                        break;
                    }
                }
                lambda = if lambda == 0.0 {
                    LAMBDA_INITIAL
                } else {
                    lambda * LAMBDA_FACTOR
                };
            }
            if !solved_any {
                return Err(PoseGraphError::NotPositiveDefinite {
                    iteration: iterations,
                });
            }
            if !accepted {
                // No step, however damped, lowers the cost: the estimate is stationary.
                converged = true;
            }
        }

        let edge_weights = self
            .edges
            .iter()
            .map(|edge| edge.loss.weight(squared_mahalanobis(&self.nodes, edge)))
            .collect();
        Ok(OptimiseReport {
            iterations,
            initial_cost,
            final_cost: cost,
            edge_weights,
            converged,
        })
    }

    fn check_node(&self, node: usize) -> Result<(), PoseGraphError> {
        if node < self.nodes.len() {
            Ok(())
        } else {
            Err(PoseGraphError::NodeOutOfRange {
                node,
                node_count: self.nodes.len(),
            })
        }
    }

    fn check_edge(&self, e: usize) -> Result<&Edge, PoseGraphError> {
        self.edges.get(e).ok_or(PoseGraphError::EdgeOutOfRange {
            edge: e,
            edge_count: self.edges.len(),
        })
    }
}

/// Whether every component of the pose, heading included, is finite.
fn pose_is_finite(p: &Pose2) -> bool {
    p.x().is_finite() && p.y().is_finite() && p.theta().is_finite()
}

/// Why `omega` is not a usable information matrix, if it is not.
fn information_problem(omega: &Matrix3<f64>) -> Option<&'static str> {
    if !omega.iter().all(|v| v.is_finite()) {
        return Some("is not finite");
    }
    let scale = omega.amax();
    if (omega - omega.transpose()).amax() > INFORMATION_SYMMETRY_TOLERANCE * scale {
        return Some("is not symmetric");
    }
    let symmetric = (omega + omega.transpose()) * 0.5;
    let min_eigenvalue = symmetric.symmetric_eigenvalues().min();
    if min_eigenvalue.is_nan() || min_eigenvalue < -INFORMATION_SYMMETRY_TOLERANCE * scale {
        return Some("is not positive semidefinite");
    }
    None
}

/// The (x, y, θ) of `Z⁻¹ ∘ (X_from⁻¹ ∘ X_to)`, θ in (−π, π].
fn error_vector(from: &Pose2, to: &Pose2, measurement: &Pose2) -> Vector3<f64> {
    let err = measurement.inverse().compose(&from.between(to));
    Vector3::new(err.x(), err.y(), err.theta())
}

/// The error of an edge and its Jacobians with respect to the global (x, y, θ) of its `from`
/// and `to` nodes (see the module documentation).
fn linearise(
    from: &Pose2,
    to: &Pose2,
    measurement: &Pose2,
) -> (Vector3<f64>, Matrix3<f64>, Matrix3<f64>) {
    let e = error_vector(from, to, measurement);
    let (si, ci) = from.theta().sin_cos();
    let (sz, cz) = measurement.theta().sin_cos();
    let dx_m = to.x() - from.x();
    let dy_m = to.y() - from.y();
    // R_zᵀ R_iᵀ = R(θ_i + θ_z)ᵀ.
    let c = cz * ci - sz * si;
    let s = sz * ci + cz * si;
    // (∂R_iᵀ/∂θ_i)(t_j − t_i), then rotated by R_zᵀ.
    let u0 = -si * dx_m + ci * dy_m;
    let u1 = -ci * dx_m - si * dy_m;
    let d0 = cz * u0 + sz * u1;
    let d1 = -sz * u0 + cz * u1;
    let jac_from = Matrix3::new(-c, -s, d0, s, -c, d1, 0.0, 0.0, -1.0);
    let jac_to = Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0);
    (e, jac_from, jac_to)
}

/// `eᵀΩe` of `edge` at the estimate `nodes`, clamped at 0 against rounding.
fn squared_mahalanobis(nodes: &[Pose2], edge: &Edge) -> f64 {
    let e = error_vector(&nodes[edge.from], &nodes[edge.to], &edge.measurement);
    (e.transpose() * edge.error_information() * e)[(0, 0)].max(0.0)
}

/// `Σ ρ(eᵀΩe)` over `edges` at the estimate `nodes`, summed in edge order.
fn total_cost(nodes: &[Pose2], edges: &[Edge]) -> f64 {
    edges
        .iter()
        .map(|edge| edge.loss.cost(squared_mahalanobis(nodes, edge)))
        .sum()
}

/// Where a 3×3 block lives in the CSC value array: entry (row l, column k) of the block is at
/// `base + k·stride + l`.
#[derive(Debug, Clone, Copy)]
struct Slot {
    base: usize,
    stride: usize,
}

/// The blocks of the Hessian one edge writes: the diagonal blocks of its free ends and, when
/// both are free, the two off-diagonal blocks, with the free ends' block indices.
#[derive(Debug, Clone, Copy, Default)]
struct EdgeSlots {
    from: Option<(usize, Slot)>,
    to: Option<(usize, Slot)>,
    from_to: Option<Slot>,
    to_from: Option<Slot>,
}

/// The free nodes in a minimum-degree elimination order (Tinney–Walker, on the node graph;
/// ties to the lower node). In natural order a trajectory's loop closures fill the Cholesky
/// factor between the two ends of every loop: on the Intel lab's 900 nodes and 850 closures
/// the factorisation took seconds, and one optimisation most of a replay's time. Eliminating
/// the node of fewest remaining neighbours first keeps the factor sparse. Deterministic: the
/// graph and the order are kept in ordered sets.
fn minimum_degree_order(free: &[bool], edges: &[Edge]) -> Vec<usize> {
    use std::collections::BTreeSet;
    let n = free.len();
    let mut adjacent: Vec<BTreeSet<usize>> = vec![BTreeSet::new(); n];
    for e in edges {
        if free[e.from] && free[e.to] && e.from != e.to {
            adjacent[e.from].insert(e.to);
            adjacent[e.to].insert(e.from);
        }
    }
    let mut queue: BTreeSet<(usize, usize)> = (0..n)
        .filter(|&v| free[v])
        .map(|v| (adjacent[v].len(), v))
        .collect();
    let mut order = Vec::with_capacity(queue.len());
    while let Some((_, v)) = queue.pop_first() {
        order.push(v);
        let neighbours: Vec<usize> = std::mem::take(&mut adjacent[v]).into_iter().collect();
        for &a in &neighbours {
            queue.remove(&(adjacent[a].len(), a));
            adjacent[a].remove(&v);
        }
        // The eliminated node's neighbours become a clique (the fill).
        for (i, &a) in neighbours.iter().enumerate() {
            for &b in &neighbours[i + 1..] {
                adjacent[a].insert(b);
                adjacent[b].insert(a);
            }
        }
        for &a in &neighbours {
            queue.insert((adjacent[a].len(), a));
        }
    }
    order
}

/// The sparse normal equations of one graph: which nodes are unknowns, the block pattern of the
/// Hessian and its symbolic Cholesky factorisation. Built once per optimisation.
struct System {
    /// The node of each unknown block, in elimination order ([`minimum_degree_order`]).
    block_node: Vec<usize>,
    /// Per edge, the blocks it writes.
    edge_slots: Vec<EdgeSlots>,
    /// Index into the value array of each diagonal entry, in unknown order.
    diagonal: Vec<usize>,
    /// Number of stored entries of the (full, symmetric) Hessian.
    nnz: usize,
    symbolic: CscSymbolicCholesky,
    #[cfg(test)]
    pattern: SparsityPattern,
}

impl System {
    fn new(node_count: usize, fixed: &[bool], edges: &[Edge]) -> Result<Self, PoseGraphError> {
        // Nodes that take part: free and with at least one edge.
        let mut has_edge = vec![false; node_count];
        for edge in edges {
            has_edge[edge.from] = true;
            has_edge[edge.to] = true;
        }
        check_anchored(node_count, fixed, edges, &has_edge)?;
        let mut block_of = vec![None; node_count];
        let mut block_node = Vec::new();
        let free: Vec<bool> = (0..node_count).map(|n| has_edge[n] && !fixed[n]).collect();
        for node in minimum_degree_order(&free, edges) {
            block_of[node] = Some(block_node.len());
            block_node.push(node);
        }
        let blocks = block_node.len();

        // Block rows of each block column: the diagonal and each free neighbour.
        let mut rows: Vec<Vec<usize>> = (0..blocks).map(|b| vec![b]).collect();
        for edge in edges {
            if let (Some(i), Some(j)) = (block_of[edge.from], block_of[edge.to]) {
                rows[i].push(j);
                rows[j].push(i);
            }
        }
        for r in &mut rows {
            r.sort_unstable();
            r.dedup();
        }
        let mut start = Vec::with_capacity(blocks + 1);
        start.push(0);
        for r in &rows {
            start.push(start[start.len() - 1] + r.len());
        }
        let nnz = 9 * start[blocks];
        let dim = 3 * blocks;
        let mut col_offsets = Vec::with_capacity(dim + 1);
        let mut row_indices = Vec::with_capacity(nnz);
        for (c, r) in rows.iter().enumerate() {
            for k in 0..3 {
                col_offsets.push(9 * start[c] + 3 * k * r.len());
                for &b in r {
                    row_indices.extend([3 * b, 3 * b + 1, 3 * b + 2]);
                }
            }
        }
        col_offsets.push(nnz);

        let slot = |row: usize, col: usize| -> Slot {
            // Every block looked up here was inserted above.
            let p = rows[col].binary_search(&row).unwrap_or(0);
            Slot {
                base: 9 * start[col] + 3 * p,
                stride: 3 * rows[col].len(),
            }
        };
        let edge_slots = edges
            .iter()
            .map(|edge| {
                let (i, j) = (block_of[edge.from], block_of[edge.to]);
                EdgeSlots {
                    from: i.map(|i| (i, slot(i, i))),
                    to: j.map(|j| (j, slot(j, j))),
                    from_to: i.zip(j).map(|(i, j)| slot(i, j)),
                    to_from: i.zip(j).map(|(i, j)| slot(j, i)),
                }
            })
            .collect();
        let diagonal = (0..blocks)
            .flat_map(|b| {
                let s = slot(b, b);
                (0..3).map(move |k| s.base + k * s.stride + k)
            })
            .collect();

        let pattern =
            SparsityPattern::try_from_offsets_and_indices(dim, dim, col_offsets, row_indices)
                .map_err(|e| PoseGraphError::InvalidSparsity(e.to_string()))?;
        #[cfg(test)]
        let symbolic = CscSymbolicCholesky::factor(pattern.clone());
        #[cfg(not(test))]
        let symbolic = CscSymbolicCholesky::factor(pattern);
        Ok(Self {
            block_node,
            edge_slots,
            diagonal,
            nnz,
            symbolic,
            #[cfg(test)]
            pattern,
        })
    }

    /// Number of unknowns.
    fn dim(&self) -> usize {
        3 * self.block_node.len()
    }

    /// The IRLS-weighted Hessian `Σ JᵀwΩJ` (CSC values) and gradient `Σ JᵀwΩe` at `nodes`.
    fn assemble(&self, nodes: &[Pose2], edges: &[Edge]) -> (Vec<f64>, Vec<f64>) {
        let mut h = vec![0.0; self.nnz];
        let mut g = vec![0.0; self.dim()];
        for (edge, slots) in edges.iter().zip(&self.edge_slots) {
            if slots.from.is_none() && slots.to.is_none() {
                continue;
            }
            let (e, jac_from, jac_to) =
                linearise(&nodes[edge.from], &nodes[edge.to], &edge.measurement);
            let omega = edge.error_information();
            let s = (e.transpose() * omega * e)[(0, 0)].max(0.0);
            let weighted = omega * edge.loss.weight(s);
            let we = weighted * e;
            let wjf = weighted * jac_from;
            let wjt = weighted * jac_to;
            if let Some((i, slot)) = slots.from {
                add_block(&mut h, slot, &(jac_from.transpose() * wjf));
                add_vector(&mut g, i, &(jac_from.transpose() * we));
            }
            if let Some((j, slot)) = slots.to {
                add_block(&mut h, slot, &(jac_to.transpose() * wjt));
                add_vector(&mut g, j, &(jac_to.transpose() * we));
            }
            if let (Some(ij), Some(ji)) = (slots.from_to, slots.to_from) {
                let block = jac_from.transpose() * wjt;
                add_block(&mut h, ij, &block);
                add_block(&mut h, ji, &block.transpose());
            }
        }
        (h, g)
    }

    /// Solves `(H + λ·D) δ = −g`, D the clamped diagonal of H; `None` if the damped Hessian is
    /// not positive definite or the step is not finite.
    fn solve(&self, hessian: &[f64], gradient: &[f64], lambda: f64) -> Option<Vec<f64>> {
        let mut values = hessian.to_vec();
        if lambda > 0.0 {
            let (lo, hi) = DAMPING_DIAGONAL_RANGE;
            for &d in &self.diagonal {
                values[d] += lambda * values[d].clamp(lo, hi);
            }
        }
        let factor = CscCholesky::factor_numerical(self.symbolic.clone(), &values).ok()?;
        let rhs = DMatrix::from_iterator(gradient.len(), 1, gradient.iter().map(|g| -g));
        let step = factor.solve(&rhs);
        step.iter()
            .all(|v| v.is_finite())
            .then(|| step.iter().copied().collect())
    }

    /// `nodes` with `step` added to the (x, y, θ) of each unknown.
    fn apply(&self, nodes: &[Pose2], step: &[f64]) -> Vec<Pose2> {
        let mut out = nodes.to_vec();
        for (b, &node) in self.block_node.iter().enumerate() {
            let p = &nodes[node];
            out[node] = Pose2::new(
                p.x() + step[3 * b],
                p.y() + step[3 * b + 1],
                p.theta() + step[3 * b + 2],
            );
        }
        out
    }
}

/// Fails if some edge lies in a connected component with no fixed node.
fn check_anchored(
    node_count: usize,
    fixed: &[bool],
    edges: &[Edge],
    has_edge: &[bool],
) -> Result<(), PoseGraphError> {
    fn find(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    let mut parent: Vec<usize> = (0..node_count).collect();
    for edge in edges {
        let a = find(&mut parent, edge.from);
        let b = find(&mut parent, edge.to);
        if a != b {
            parent[a.max(b)] = a.min(b);
        }
    }
    let mut anchored = vec![false; node_count];
    for (node, _) in fixed.iter().enumerate().filter(|(_, f)| **f) {
        let root = find(&mut parent, node);
        anchored[root] = true;
    }
    for (node, _) in has_edge.iter().enumerate().filter(|(_, h)| **h) {
        if !anchored[find(&mut parent, node)] {
            return Err(PoseGraphError::Unanchored { node });
        }
    }
    Ok(())
}

fn add_block(values: &mut [f64], slot: Slot, block: &Matrix3<f64>) {
    for k in 0..3 {
        for l in 0..3 {
            values[slot.base + k * slot.stride + l] += block[(l, k)];
        }
    }
}

fn add_vector(values: &mut [f64], block: usize, v: &Vector3<f64>) {
    for l in 0..3 {
        values[3 * block + l] += v[l];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra_sparse::CscMatrix;
    use std::f64::consts::{FRAC_PI_2, PI};
    use std::time::Instant;

    /// SplitMix64: a tiny deterministic generator, so the tests need no extra crates.
    struct Rng(u64);

    impl Rng {
        fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }

        /// Uniform in [0, 1).
        fn uniform(&mut self) -> f64 {
            (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
        }

        fn range(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.uniform()
        }

        /// Standard normal, Box–Muller.
        fn normal(&mut self) -> f64 {
            let u1 = 1.0 - self.uniform();
            let u2 = self.uniform();
            (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
        }
    }

    fn max_position_error_m(estimate: &[Pose2], truth: &[Pose2]) -> f64 {
        estimate
            .iter()
            .zip(truth)
            .map(|(e, t)| e.distance_m(t))
            .fold(0.0, f64::max)
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let mut rng = Rng(7);
        let h = 1e-6;
        for _ in 0..200 {
            let pose = |rng: &mut Rng| {
                Pose2::new(
                    rng.range(-20.0, 20.0),
                    rng.range(-20.0, 20.0),
                    rng.range(-PI, PI),
                )
            };
            let from = pose(&mut rng);
            let to = pose(&mut rng);
            let measurement = pose(&mut rng);
            let (e, jac_from, jac_to) = linearise(&from, &to, &measurement);
            if e.z.abs() > 3.0 {
                continue; // too close to the ±π wrap for a central difference
            }
            for (which, jac) in [(0, jac_from), (1, jac_to)] {
                for k in 0..3 {
                    let perturb = |d: f64| {
                        let p = if which == 0 { &from } else { &to };
                        let mut v = [p.x(), p.y(), p.theta()];
                        v[k] += d;
                        let q = Pose2::new(v[0], v[1], v[2]);
                        if which == 0 {
                            error_vector(&q, &to, &measurement)
                        } else {
                            error_vector(&from, &q, &measurement)
                        }
                    };
                    let numeric = (perturb(h) - perturb(-h)) / (2.0 * h);
                    let analytic = jac.column(k);
                    let scale = 1.0 + analytic.amax();
                    assert!(
                        (numeric - analytic).amax() < 1e-6 * scale,
                        "node {which} coordinate {k}: numeric {numeric:?} analytic {analytic:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn loss_weight_is_the_derivative_of_its_cost() {
        for loss in [
            RobustLoss::None,
            RobustLoss::Huber { delta: 1.5 },
            RobustLoss::Cauchy { c: 2.0 },
        ] {
            for s in [0.01, 0.5, 1.0, 2.0, 2.3, 10.0, 1e4] {
                let h = 1e-6 * s;
                let numeric = (loss.cost(s + h) - loss.cost(s - h)) / (2.0 * h);
                let w = loss.weight(s);
                assert!(
                    (numeric - w).abs() < 1e-6,
                    "{loss:?} at s = {s}: {numeric} vs {w}"
                );
                assert!(w > 0.0 && w <= 1.0);
                assert!(
                    loss.cost(s) <= s + 1e-12,
                    "a robust loss never exceeds least squares"
                );
            }
        }
    }

    #[test]
    fn residual_is_zero_at_the_truth_and_wraps_theta() {
        let mut g = PoseGraph::new();
        let a = g.add_node(Pose2::new(1.0, 2.0, 3.0));
        let b = g.add_node(Pose2::new(-1.0, 0.5, -3.0));
        let truth = g.nodes()[a].between(&g.nodes()[b]);
        let info = Edge::diagonal_information(0.1, 0.2, 0.05);
        let e0 = g.add_edge(Edge::new(a, b, truth, info)).unwrap();
        let r = g.edge_residual(e0).unwrap();
        assert!(r.iter().all(|v| v.abs() < 1e-12), "{r:?}");
        // Heading off by 0.1 rad across the ±π seam: θ_j − θ_i − θ_z = −6.1 + ... wraps to 0.1.
        let off = truth.compose(&Pose2::new(0.0, 0.0, -0.1));
        let e1 = g.add_edge(Edge::new(a, b, off, info)).unwrap();
        let r = g.edge_residual(e1).unwrap();
        assert!((r[2] - 0.1).abs() < 1e-12, "{r:?}");
        assert!((g.edge_mahalanobis(e1).unwrap() - 0.1 / 0.05).abs() < 1e-9);
    }

    #[test]
    fn information_is_in_the_from_frame() {
        // `to` is displaced 1 m along from's x axis from where the measurement (which turns by
        // 90°) puts it; only x is uncertain in from's frame, so the residual counts fully.
        let mut g = PoseGraph::new();
        let a = g.add_node(Pose2::identity());
        let b = g.add_node(Pose2::new(1.0, 0.0, FRAC_PI_2));
        let z = Pose2::new(0.0, 0.0, FRAC_PI_2);
        let info = Matrix3::from_diagonal(&Vector3::new(1.0, 0.0, 0.0));
        let e = g.add_edge(Edge::new(a, b, z, info)).unwrap();
        // In the measured pose's frame the displacement is along −y.
        let r = g.edge_residual(e).unwrap();
        assert!((r[0]).abs() < 1e-12 && (r[1] + 1.0).abs() < 1e-12, "{r:?}");
        assert!((g.edge_mahalanobis(e).unwrap() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn sparse_hessian_matches_dense_assembly() {
        let mut rng = Rng(3);
        let mut g = PoseGraph::new();
        for _ in 0..8 {
            g.add_node(Pose2::new(
                rng.range(-5.0, 5.0),
                rng.range(-5.0, 5.0),
                rng.range(-PI, PI),
            ));
        }
        g.set_fixed(3, true).unwrap();
        let info = Matrix3::new(50.0, 5.0, 1.0, 5.0, 80.0, -2.0, 1.0, -2.0, 300.0);
        for (i, j) in [
            (0, 1),
            (1, 2),
            (2, 3),
            (3, 4),
            (4, 5),
            (5, 6),
            (6, 7),
            (7, 1),
            (5, 2),
            (2, 5),
            (0, 3),
        ] {
            let z = Pose2::new(
                rng.range(-2.0, 2.0),
                rng.range(-2.0, 2.0),
                rng.range(-PI, PI),
            );
            g.add_edge(Edge::new(i, j, z, info).with_loss(RobustLoss::Huber { delta: 2.0 }))
                .unwrap();
        }
        let system = System::new(g.nodes().len(), &g.fixed, g.edges()).unwrap();
        let (h, grad) = system.assemble(g.nodes(), g.edges());
        let sparse = CscMatrix::try_from_pattern_and_values(system.pattern.clone(), h).unwrap();
        let sparse = DMatrix::from(&sparse);

        let n = g.nodes().len();
        let block_of = |node: usize| system.block_node.iter().position(|&b| b == node);
        let mut dense = DMatrix::<f64>::zeros(3 * n, 3 * n);
        let mut dense_g = DMatrix::<f64>::zeros(3 * n, 1);
        for edge in g.edges() {
            let (e, a, b) = linearise(
                &g.nodes()[edge.from],
                &g.nodes()[edge.to],
                &edge.measurement,
            );
            let omega = edge.error_information();
            let w = edge.loss.weight((e.transpose() * omega * e)[(0, 0)]);
            let mut j = DMatrix::<f64>::zeros(3, 3 * n);
            j.view_mut((0, 3 * edge.from), (3, 3)).copy_from(&a);
            j.view_mut((0, 3 * edge.to), (3, 3)).copy_from(&b);
            let om = DMatrix::from_column_slice(3, 3, (omega * w).as_slice());
            let ev = DMatrix::from_column_slice(3, 1, e.as_slice());
            dense += j.transpose() * &om * &j;
            dense_g += j.transpose() * &om * ev;
        }
        for (bi, &ni) in system.block_node.iter().enumerate() {
            for (bj, &nj) in system.block_node.iter().enumerate() {
                let s = sparse.view((3 * bi, 3 * bj), (3, 3));
                let d = dense.view((3 * ni, 3 * nj), (3, 3));
                assert!((s - d).amax() < 1e-9, "block ({ni}, {nj})");
            }
            let gs = DMatrix::from_column_slice(3, 1, &grad[3 * bi..3 * bi + 3]);
            assert!((gs - dense_g.view((3 * ni, 0), (3, 1))).amax() < 1e-9);
        }
        assert!(block_of(0).is_none() && block_of(3).is_none());
        assert_eq!(system.dim(), 3 * 6);
    }

    /// Ground truth of a 10 m square walked in 1 m steps, 10 nodes a side, turning 90° at each
    /// corner.
    fn square_truth() -> Vec<Pose2> {
        let corners = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)];
        (0..40)
            .map(|i| {
                let side = i / 10;
                let k = (i % 10) as f64;
                let theta = side as f64 * FRAC_PI_2;
                let (cx, cy) = corners[side];
                Pose2::new(cx + k * theta.cos(), cy + k * theta.sin(), theta)
            })
            .collect()
    }

    /// The noise model and drift of the square-loop tests.
    #[derive(Debug, Clone, Copy)]
    struct Square {
        sigma_xy_m: f64,
        sigma_theta_rad: f64,
        heading_bias_rad: f64,
    }

    /// Scan-matcher-like noise (2 cm, 0.17°) and a heading bias of 1σ per step, which drifts the
    /// dead-reckoned square by about 0.75 m.
    const SQUARE: Square = Square {
        sigma_xy_m: 0.02,
        sigma_theta_rad: 0.003,
        heading_bias_rad: 0.003,
    };

    impl Square {
        fn information(&self) -> Matrix3<f64> {
            Edge::diagonal_information(self.sigma_xy_m, self.sigma_xy_m, self.sigma_theta_rad)
        }

        /// The square with sequential edges that each turn `heading_bias_rad` too far, the nodes
        /// dead-reckoned from them, and one true loop closure from the last node to the first.
        fn drifting(&self, loss: RobustLoss) -> (PoseGraph, Vec<Pose2>) {
            let truth = square_truth();
            let info = self.information();
            let mut g = PoseGraph::new();
            g.add_node(truth[0]);
            for i in 0..truth.len() - 1 {
                let z = truth[i].between(&truth[i + 1]).compose(&Pose2::new(
                    0.0,
                    0.0,
                    self.heading_bias_rad,
                ));
                let next = g.nodes()[i].compose(&z);
                g.add_node(next);
                g.add_edge(Edge::new(i, i + 1, z, info).with_loss(loss))
                    .unwrap();
            }
            let last = truth.len() - 1;
            g.add_edge(Edge::new(last, 0, truth[last].between(&truth[0]), info).with_loss(loss))
                .unwrap();
            (g, truth)
        }

        /// Adds the false loop closure: node 20 claimed to be 3 m ahead of node 5.
        fn add_false_closure(&self, g: &mut PoseGraph, loss: RobustLoss) -> usize {
            g.add_edge(
                Edge::new(5, 20, Pose2::new(3.0, 0.0, 0.0), self.information()).with_loss(loss),
            )
            .unwrap()
        }

        /// Runs the square with a false loop closure; returns (max error m, false edge weight,
        /// smallest true edge weight).
        fn with_false_closure(&self, loss: RobustLoss) -> (f64, f64, f64) {
            let (mut g, truth) = self.drifting(loss);
            let false_edge = self.add_false_closure(&mut g, loss);
            let params = PoseGraphParams {
                max_iterations: 50,
                ..PoseGraphParams::default()
            };
            let report = g.optimise(&params).unwrap();
            let error_m = max_position_error_m(g.nodes(), &truth);
            let false_weight = report.edge_weights[false_edge];
            let min_true_weight = report.edge_weights[..false_edge]
                .iter()
                .copied()
                .fold(1.0, f64::min);
            println!(
                "{self:?} {loss:?}: max error {error_m:.4} m, false edge weight {false_weight:.2e}, \
                 smallest true weight {min_true_weight:.3}, {} iterations, converged {}",
                report.iterations, report.converged
            );
            assert!(report.converged, "{loss:?} did not converge");
            (error_m, false_weight, min_true_weight)
        }
    }

    #[test]
    fn square_loop_closure_removes_drift() {
        let (mut g, truth) = SQUARE.drifting(RobustLoss::None);
        let before_m = max_position_error_m(g.nodes(), &truth);
        let last_before_m = g.nodes()[39].distance_m(&truth[39]);
        let report = g.optimise(&PoseGraphParams::default()).unwrap();
        let after_m = max_position_error_m(g.nodes(), &truth);
        let last_after_m = g.nodes()[39].distance_m(&truth[39]);
        println!(
            "square: max error {before_m:.3} m → {after_m:.4} m, last node {last_before_m:.3} m → {last_after_m:.4} m, \
             cost {:.2} → {:.4} in {} iterations",
            report.initial_cost, report.final_cost, report.iterations
        );
        assert!(report.converged);
        assert!(before_m > 0.5, "the test needs real drift: {before_m}");
        assert!(last_after_m < 0.03, "last node off by {last_after_m} m");
        assert!(
            after_m < 0.05 * before_m,
            "max error {after_m} m vs {before_m} m before"
        );
        assert!(report.final_cost < report.initial_cost);
        assert_eq!(g.nodes()[0], truth[0], "the fixed node moved");
        assert!(report.edge_weights.iter().all(|&w| w == 1.0));
    }

    #[test]
    fn cauchy_loss_rejects_a_false_loop_closure() {
        let (error_m, false_weight, min_true_weight) =
            SQUARE.with_false_closure(RobustLoss::Cauchy { c: 3.0 });
        assert!(error_m < 0.05, "max error {error_m} m");
        assert!(false_weight < 1e-3, "false edge weight {false_weight}");
        assert!(
            min_true_weight > 0.5,
            "a true edge was down-weighted to {min_true_weight}"
        );
    }

    #[test]
    fn huber_loss_resists_a_false_loop_closure() {
        let (error_m, false_weight, min_true_weight) =
            SQUARE.with_false_closure(RobustLoss::Huber { delta: 2.0 });
        assert!(error_m < 0.25, "max error {error_m} m");
        assert!(false_weight < 0.01, "false edge weight {false_weight}");
        assert!(min_true_weight > 0.5 && false_weight < 0.1 * min_true_weight);
    }

    #[test]
    fn without_a_robust_loss_a_false_loop_closure_wrecks_the_map() {
        let (error_m, false_weight, _) = SQUARE.with_false_closure(RobustLoss::None);
        assert!(error_m > 2.0, "max error only {error_m} m");
        assert_eq!(false_weight, 1.0);
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let info = Matrix3::identity();
        let z = Pose2::new(1.0, 0.0, 0.0);
        let mut g = PoseGraph::new();
        assert_eq!(
            g.optimise(&PoseGraphParams::default()),
            Err(PoseGraphError::EmptyGraph)
        );
        let a = g.add_node(Pose2::identity());
        let b = g.add_node(Pose2::new(1.0, 0.0, 0.0));
        assert_eq!(
            g.add_edge(Edge::new(a, 7, z, info)),
            Err(PoseGraphError::NodeOutOfRange {
                node: 7,
                node_count: 2
            })
        );
        assert_eq!(
            g.add_edge(Edge::new(a, a, z, info)),
            Err(PoseGraphError::SelfLoop { node: a })
        );
        let nan = Pose2::new(f64::NAN, 0.0, 0.0);
        assert_eq!(
            g.add_edge(Edge::new(a, b, nan, info)),
            Err(PoseGraphError::NonFiniteMeasurement { from: a, to: b })
        );
        let nan_heading = Pose2::new(0.0, 0.0, f64::NAN);
        assert!(matches!(
            g.add_edge(Edge::new(a, b, nan_heading, info)),
            Err(PoseGraphError::NonFiniteMeasurement { .. })
        ));
        let mut bad_info = info;
        bad_info[(1, 1)] = f64::INFINITY;
        assert!(matches!(
            g.add_edge(Edge::new(a, b, z, bad_info)),
            Err(PoseGraphError::InvalidInformation { .. })
        ));
        assert!(matches!(
            g.add_edge(Edge::new(a, b, z, -info)),
            Err(PoseGraphError::InvalidInformation { .. })
        ));
        let mut asymmetric = info;
        asymmetric[(0, 1)] = 0.5;
        assert!(matches!(
            g.add_edge(Edge::new(a, b, z, asymmetric)),
            Err(PoseGraphError::InvalidInformation { .. })
        ));
        for loss in [
            RobustLoss::Huber { delta: -1.0 },
            RobustLoss::Huber { delta: f64::NAN },
            RobustLoss::Cauchy { c: 0.0 },
        ] {
            assert!(matches!(
                g.add_edge(Edge::new(a, b, z, info).with_loss(loss)),
                Err(PoseGraphError::InvalidLoss { .. })
            ));
        }
        assert!(g.edges().is_empty(), "a rejected edge was kept");
        assert_eq!(
            g.edge_residual(0),
            Err(PoseGraphError::EdgeOutOfRange {
                edge: 0,
                edge_count: 0
            })
        );
        assert!(g.edge_mahalanobis(3).is_err());
        assert!(g.set_fixed(9, true).is_err());
        assert!(g.set_node(9, Pose2::identity()).is_err());
        assert_eq!(
            g.set_node(b, nan),
            Err(PoseGraphError::NonFiniteNode { node: b })
        );
        assert!(!g.is_fixed(9));

        // Nodes but no edges: nothing to do.
        let report = g.optimise(&PoseGraphParams::default()).unwrap();
        assert!(report.converged && report.iterations == 0 && report.final_cost == 0.0);

        // A free component with no fixed node.
        let c = g.add_node(Pose2::new(2.0, 0.0, 0.0));
        g.add_edge(Edge::new(b, c, z, info)).unwrap();
        assert_eq!(
            g.optimise(&PoseGraphParams::default()),
            Err(PoseGraphError::Unanchored { node: b })
        );
        g.add_edge(Edge::new(a, b, z, info)).unwrap();
        assert!(g.optimise(&PoseGraphParams::default()).is_ok());

        // A non-finite node pose slipped in through add_node.
        g.add_node(nan);
        assert_eq!(
            g.optimise(&PoseGraphParams::default()),
            Err(PoseGraphError::NonFiniteNode { node: 3 })
        );

        let bad_params = PoseGraphParams {
            tolerance: f64::NAN,
            ..PoseGraphParams::default()
        };
        assert!(matches!(
            g.optimise(&bad_params),
            Err(PoseGraphError::InvalidParam { .. })
        ));
    }

    #[test]
    fn fixed_nodes_stay_and_free_nodes_move() {
        let (mut g, truth) = SQUARE.drifting(RobustLoss::None);
        g.set_fixed(0, false).unwrap();
        g.set_fixed(20, true).unwrap();
        g.set_node(20, truth[20]).unwrap();
        let report = g.optimise(&PoseGraphParams::default()).unwrap();
        assert!(report.converged);
        assert_eq!(g.nodes()[20], truth[20]);
        assert!(g.is_fixed(20) && !g.is_fixed(0));
        assert!(max_position_error_m(g.nodes(), &truth) < 0.1);
    }

    #[test]
    fn optimisation_is_deterministic() {
        let run = || {
            let (mut g, _) = SQUARE.drifting(RobustLoss::Cauchy { c: 3.0 });
            SQUARE.add_false_closure(&mut g, RobustLoss::Cauchy { c: 3.0 });
            let report = g.optimise(&PoseGraphParams::default()).unwrap();
            let bits: Vec<[u64; 3]> = g
                .nodes()
                .iter()
                .map(|p| [p.x().to_bits(), p.y().to_bits(), p.theta().to_bits()])
                .collect();
            (bits, report)
        };
        assert_eq!(run(), run());
    }

    /// 2000 nodes driving 10 laps of a 200-node circle, with noisy sequential edges and 50 noisy
    /// loop closures (most to the previous lap, every fifth to the first).
    fn large_graph() -> (PoseGraph, Vec<Pose2>, usize) {
        const LAP_NODES: usize = 200;
        const LAPS: usize = 10;
        const RADIUS_M: f64 = 30.0;
        let (sigma_xy_m, sigma_theta_rad) = (0.02, 0.002);
        let mut rng = Rng(2016);
        let truth: Vec<Pose2> = (0..LAP_NODES * LAPS)
            .map(|k| {
                let phi = 2.0 * PI * k as f64 / LAP_NODES as f64;
                // A slowly widening spiral, so laps are distinct.
                let r = RADIUS_M + 0.01 * k as f64;
                Pose2::new(r * phi.cos(), r * phi.sin(), phi + FRAC_PI_2)
            })
            .collect();
        let info = Edge::diagonal_information(sigma_xy_m, sigma_xy_m, sigma_theta_rad);
        let noisy = |rng: &mut Rng, a: &Pose2, b: &Pose2| {
            a.between(b).compose(&Pose2::new(
                sigma_xy_m * rng.normal(),
                sigma_xy_m * rng.normal(),
                sigma_theta_rad * rng.normal(),
            ))
        };
        let mut g = PoseGraph::new();
        g.add_node(truth[0]);
        for k in 1..truth.len() {
            let z = noisy(&mut rng, &truth[k - 1], &truth[k]);
            let next = g.nodes()[k - 1].compose(&z);
            g.add_node(next);
            g.add_edge(Edge::new(k - 1, k, z, info)).unwrap();
        }
        let loss = RobustLoss::Huber { delta: 3.0 };
        let mut loops = 0;
        for t in 0..50 {
            let j = LAP_NODES + 7 + t * 36;
            let i = if t % 5 == 4 {
                j % LAP_NODES
            } else {
                j - LAP_NODES
            };
            let z = noisy(&mut rng, &truth[i], &truth[j]);
            g.add_edge(Edge::new(i, j, z, info).with_loss(loss))
                .unwrap();
            loops += 1;
        }
        (g, truth, loops)
    }

    #[test]
    fn large_noisy_graph_converges() {
        let (mut g, truth, loops) = large_graph();
        assert_eq!((g.nodes().len(), loops), (2000, 50));
        let before_m = max_position_error_m(g.nodes(), &truth);
        let start = Instant::now();
        let report = g.optimise(&PoseGraphParams::default()).unwrap();
        let elapsed = start.elapsed();
        let after_m = max_position_error_m(g.nodes(), &truth);
        // Degrees of freedom of the residual: 3 per edge minus 3 per free node.
        let dof = 3 * (g.edges().len() - (g.nodes().len() - 1));
        println!(
            "2000 nodes + {loops} loops: {:.1} ms, {} iterations, cost {:.1} → {:.1} (dof {dof}), \
             max error {before_m:.2} m → {after_m:.3} m",
            elapsed.as_secs_f64() * 1e3,
            report.iterations,
            report.initial_cost,
            report.final_cost
        );
        assert!(report.converged);
        assert!(report.final_cost < report.initial_cost);
        assert!(
            report.final_cost < 2.0 * dof as f64,
            "cost {} for {dof} dof",
            report.final_cost
        );
        assert!(after_m < 0.5 * before_m);
    }
}
