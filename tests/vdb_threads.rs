//! The process-wide bound on OpenVDB's (TBB's) threads. In a test binary of its own: the bound
//! is global to the process, so it must not race with other tests.

use nimbus::vdb::{self, VdbError};

#[test]
fn set_max_threads_bounds_tbb_and_replaces_the_earlier_bound() {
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
