//! The process-wide bound on OpenVDB's (TBB's) threads. In a test binary of its own: the bound
//! is global to the process, so it must not race with other tests.

use nimbus::vdb::{self, VdbError};
use std::sync::Mutex;

/// The bound is process-wide: the tests of this file take turns.
static BOUND: Mutex<()> = Mutex::new(());

#[test]
fn set_max_threads_bounds_tbb_and_replaces_the_earlier_bound() {
    let _turn = BOUND.lock().unwrap_or_else(|e| e.into_inner());
    vdb::set_max_threads(1).unwrap();
    assert_eq!(vdb::max_threads().unwrap(), 1);
    // Raising it works too: the earlier control is released, not kept alongside (TBB would
    // apply the smaller of the two).
    vdb::set_max_threads(2).unwrap();
    assert_eq!(vdb::max_threads().unwrap(), 2);
    vdb::set_max_threads(1).unwrap();
    assert_eq!(vdb::max_threads().unwrap(), 1);

    // Zero is refused with a clear message and leaves the bound as it was.
    let err = vdb::set_max_threads(0).unwrap_err();
    assert!(matches!(err, VdbError::InvalidArgument { .. }), "{err}");
    assert!(err.to_string().contains("at least 1"), "{err}");
    assert_eq!(vdb::max_threads().unwrap(), 1);
    let err = vdb::set_max_threads(usize::MAX).unwrap_err();
    assert!(matches!(err, VdbError::InvalidArgument { .. }), "{err}");
    assert_eq!(vdb::max_threads().unwrap(), 1);
}

/// Exceptions thrown on OpenVDB's TBB worker threads reach the entry point's guard (oneTBB
/// re-throws them in the calling thread): each kind becomes a status with its own message, and
/// the process lives on. Under a one-thread bound nothing runs on a worker, and the same holds.
#[test]
fn exceptions_on_tbb_worker_threads_become_errors() {
    use vdb::WorkerThrow::*;
    let _turn = BOUND.lock().unwrap_or_else(|e| e.into_inner());
    vdb::set_max_threads(2).unwrap();
    let mut on_worker_seen = false;
    for (what, needle) in [
        (OpenVdb, "thrown on a TBB worker thread"),
        (BadAlloc, "out of memory"),
        (NonStd, "unknown C++ exception"),
    ] {
        let (r, on_worker) = vdb::check_worker_exceptions(what);
        on_worker_seen |= on_worker;
        if on_worker {
            let err = r.expect_err("a throw on a worker must be reported");
            assert!(matches!(err, VdbError::Openvdb { .. }), "{what:?}: {err}");
            assert!(err.to_string().contains(needle), "{what:?}: {err}");
        } else {
            r.unwrap();
        }
    }
    let (r, _) = vdb::check_worker_exceptions(Nothing);
    r.unwrap();
    // With two threads allowed and a second of patience, a worker does join in (2 cores).
    if std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1) >= 2 {
        assert!(on_worker_seen, "no iteration ran on a TBB worker thread");
    }
    vdb::set_max_threads(1).unwrap();
    let (r, on_worker) = vdb::check_worker_exceptions(OpenVdb);
    assert!(!on_worker);
    r.unwrap();
}
