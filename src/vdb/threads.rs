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

/// What a self-check of exception transport from OpenVDB's TBB worker threads throws.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WorkerThrow {
    /// An `openvdb::ValueError`.
    OpenVdb,
    /// `std::bad_alloc`.
    BadAlloc,
    /// An `int`: not a `std::exception`.
    NonStd,
    /// Nothing.
    Nothing,
}

/// Throw `what` from a TBB worker thread inside the shim (a `tbb::parallel_for` body) and
/// return what the shim's guard made of it, plus whether the throw happened on a worker thread
/// (false when TBB ran every iteration on the caller, e.g. under a one-thread bound). Shows that
/// an exception on any OpenVDB thread reaches the calling entry point's guard (oneTBB re-throws
/// it in the caller) instead of `std::terminate`.
pub fn check_worker_exceptions(what: WorkerThrow) -> (Result<()>, bool) {
    let kind = match what {
        WorkerThrow::OpenVdb => 0,
        WorkerThrow::BadAlloc => 1,
        WorkerThrow::NonStd => 2,
        WorkerThrow::Nothing => 3,
    };
    let mut on_worker = 0i32;
    let mut st = new_status();
    // SAFETY: valid out-pointer and status pointer; the entry point is noexcept and catches
    // everything its parallel body throws.
    let code = unsafe { sys::nvdb_check_worker_exceptions(kind, &mut on_worker, &mut st) };
    (check(code, &st, Context::default()), on_worker != 0)
}
