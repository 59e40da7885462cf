//! Redundancy resolution (paper Sec. 3, Eqs. 16–24) and the reference integrator that
//! turns it into the desired trajectory (η_d, q_d, ζ_d, ζ̇_d) of the controller.
//!
//! * Task: the tool frame in the earth frame, [p_t; ω_t] = J ζ with J =
//!   [`kinematics::jacobian`](crate::dynamics::kinematics::jacobian) (6 x ndof, earth frame). The task rows are a selection of
//!   those six (default: the rows of the free vehicle DOFs, so [x, z, θ_y] for the planar
//!   model and all six in 6-DOF). The task error is e_t = [p_d − p; log(R_d Rᵀ)] (earth
//!   frame; the rotation vector is exactly θ_d − θ about y in the planar case).
//! * Resolution: ζ_d = J⁺ (ẋ_t,d + K_t e_t) + (I − J⁺ J) γ, γ = −κ ∇J_p (Eq. 18, 24).
//!   J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹ is the damped least-squares pseudo-inverse: λ = 0 (the exact
//!   Moore–Penrose inverse of Eq. 19) while the smallest singular value σ_min of J is above
//!   the threshold σ₀, and λ² = (1 − (σ_min/σ₀)²) λ_max² below it (Nakamura & Hanafusa
//!   1986; Chiaverini 1997), so that the joint velocities stay bounded through singular
//!   configurations at the price of a task error there. (The rows of J mix m/s and rad/s;
//!   σ₀ is in those mixed units.)
//! * Performance index J_p = J_p1 + J_p2 + J_p3 (Eq. 23), all with diagonal weights:
//!   J_p1 = ½ dᵀ W1 d, d = r_CG − r_CB of the whole system, earth frame (Eq. 20, Han's
//!   index). With W = B the restoring moment is ρ g ∇ (d × e_z) (for z down): only the
//!   *horizontal* part of d produces a moment; the vertical part is a righting arm, which
//!   Eq. 20 also drives to zero. W1 = diag(w, w, 0) is the horizontal-only variant.
//!   J_p2 = ½ Σ W2_i q_J,i², q_J,i = (2 q_i − (q_max + q_min)) / (q_max − q_min) (Eq. 21).
//!   J_p3 = ½ [φ θ] W3 [φ θ]ᵀ, roll and pitch of the vehicle (Eq. 22).
//! * Gradient "with respect to ζ": the vector g with dJ_p/dt = gᵀ ζ along the motion
//!   (ζ are body-frame quasi-velocities, not coordinate rates): ḋ = (J_CG − J_CB) ζ with
//!   J_CG = Σ m_i J_{c,i} / Σ m_i, J_CB = Σ ∇_i J_{b,i} / Σ ∇_i (point Jacobians of each
//!   body's centre of gravity and buoyancy), so g₁ = (J_CG − J_CB)ᵀ W1 d; g₂ on the joint
//!   rates; g₃ = T(Θ)ᵀ [W31 φ, W32 θ, 0]ᵀ on the body rates, with Θ̇ = T(Θ) ω (ZYX Euler-rate
//!   map). Hence, in the null space, dJ_p/dt = −κ gᵀ (I − J⁺J) g ≤ 0.

mod index;
mod reference;
mod resolver;
pub use index::*;
pub use reference::*;
pub use resolver::*;
