//! Maxima and minima for numbers that are never NaN where they are used. `f32::max` and
//! `f64::max` also handle NaN, which costs instructions and keeps inner loops from
//! vectorising; a compare and a select does not. On NaN-free inputs the result is the same,
//! except that of two equal-valued zeros the first is kept.

/// The larger of `a` and `b` (`a` on a tie).
#[inline(always)]
pub(crate) fn larger<T: PartialOrd>(a: T, b: T) -> T {
    if b > a { b } else { a }
}

/// The smaller of `a` and `b` (`a` on a tie).
#[inline(always)]
pub(crate) fn smaller<T: PartialOrd>(a: T, b: T) -> T {
    if b < a { b } else { a }
}
