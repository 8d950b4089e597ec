//! The phrasing files under `data/phrases/`, built into the binary: one list, read by the
//! phrasing sets ([`crate::phrases`]) and by the corpus generator ([`crate::corpus`]), which
//! must leave every held-out text out.

pub(crate) const TRAIN_FILE: (&str, &str) = (
    "train.toml",
    include_str!("../../../data/phrases/train.toml"),
);
pub(crate) const HELD_OUT_FILES: [(&str, &str); 3] = [
    (
        "development.toml",
        include_str!("../../../data/phrases/development.toml"),
    ),
    (
        "validation.toml",
        include_str!("../../../data/phrases/validation.toml"),
    ),
    ("test.toml", include_str!("../../../data/phrases/test.toml")),
];
/// Test sets in the phrasing-file form (not built-in splits), each reported once per shipped
/// model: test_everyday and test_requests (reported for the shipped model) and test_spoken
/// (written for the next).
pub(crate) const TEST_FILES: [(&str, &str); 3] = [
    (
        "test_everyday.toml",
        include_str!("../../../data/phrases/test_everyday.toml"),
    ),
    (
        "test_requests.toml",
        include_str!("../../../data/phrases/test_requests.toml"),
    ),
    (
        "test_spoken.toml",
        include_str!("../../../data/phrases/test_spoken.toml"),
    ),
];
/// Validation sets in the phrasing-file form: choices between runs are made on them, as on
/// the built-in validation split.
pub(crate) const VALIDATION_FILES: [(&str, &str); 1] = [(
    "validation_requests.toml",
    include_str!("../../../data/phrases/validation_requests.toml"),
)];
/// Texts DAJI cannot carry out: the understanding check's calibration set and its test set.
pub(crate) const OUT_OF_SCOPE_FILES: [(&str, &str); 2] = [
    (
        "out_of_scope_validation.toml",
        include_str!("../../../data/phrases/out_of_scope_validation.toml"),
    ),
    (
        "out_of_scope_test.toml",
        include_str!("../../../data/phrases/out_of_scope_test.toml"),
    ),
];
/// Every held-out file (development, the validation sets, the test sets, both out-of-scope
/// sets) as (name, text): what a training corpus must never contain.
pub(crate) fn held_out_files() -> impl Iterator<Item = (&'static str, &'static str)> {
    HELD_OUT_FILES
        .into_iter()
        .chain(VALIDATION_FILES)
        .chain(TEST_FILES)
        .chain(OUT_OF_SCOPE_FILES)
}
