//! How many threads OpenVDB (through TBB) may use in this process.

use super::error::{Context, Result, VdbError, check, new_status};
use super::sys;

/// Bound the threads OpenVDB's own parallel algorithms (TBB) may use, process-wide, to `n`
/// (≥ 1), replacing any bound set before. Rayon's pool (`--threads`) is separate: call this
/// with the same count to bound both. `n == 0` (or more than `i32::MAX`) is `InvalidArgument`
/// and leaves the current bound unchanged.
pub fn set_max_threads(n: usize) -> Result<()> {
    if n == 0 {
        return Err(VdbError::InvalidArgument {
            message: "the OpenVDB thread bound must be at least 1 (got 0)".into(),
        });
    }
    let n = i32::try_from(n).map_err(|_| VdbError::InvalidArgument {
        message: format!("the OpenVDB thread bound {n} is larger than {}", i32::MAX),
    })?;
    let mut st = new_status();
    // SAFETY: plain integer argument and a valid status pointer.
    let code = unsafe { sys::nvdb_set_max_threads(n, &mut st) };
    check(code, &st, Context::default())
}

/// The number of threads OpenVDB (TBB) may use now: the bound of [`set_max_threads`], or TBB's
/// default (the hardware concurrency) when none was set.
pub fn max_threads() -> Result<usize> {
    let mut n: usize = 0;
    let mut st = new_status();
    // SAFETY: valid out-pointer and status pointer.
    let code = unsafe { sys::nvdb_max_threads(&mut n, &mut st) };
    check(code, &st, Context::default())?;
    Ok(n)
}
