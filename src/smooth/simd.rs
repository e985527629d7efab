//! Runtime choice of vector width for the hot loops of the smoothers and the estimator.
//!
//! [`multiversion!`] wraps an `#[inline(always)]` loop body in a function that runs it
//! compiled for AVX2 when the CPU has it (checked once per call, a cached flag) and for the
//! baseline x86-64 (SSE2) otherwise. Only the register width differs: no fused multiply-add
//! is enabled and each loop keeps its own order of operations, so both versions give the
//! same bits.

/// `multiversion! { /// docs \n pub(crate) fn name(arg: Type, ...) -> Ret = body; }` defines
/// `name` calling the `#[inline(always)]` function `body` with the same arguments.
macro_rules! multiversion {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident: $t:ty),* $(,)?) $(-> $r:ty)? = $body:path;) => {
        $(#[$m])*
        #[allow(clippy::too_many_arguments)]
        $vis fn $name($($arg: $t),*) $(-> $r)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                #[allow(clippy::too_many_arguments)]
                fn wide($($arg: $t),*) $(-> $r)? {
                    $body($($arg),*)
                }
                if std::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU supports AVX2 (checked just above).
                    return unsafe { wide($($arg),*) };
                }
            }
            $body($($arg),*)
        }
    };
}

pub(crate) use multiversion;
