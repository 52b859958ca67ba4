//! The right-of-way POMDP of the paper (`M = <S, A, T, R, Ω, O, γ, b0>`).

mod action;

pub use action::RowAction;
