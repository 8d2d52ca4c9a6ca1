//! With feature `libkhepera`, tell the linker where libkhepera is (`LIBKHEPERA_DIR`, e.g. the
//! K-Team SDK's `lib` folder when cross-compiling). Without the feature this does nothing.

fn main() {
    println!("cargo:rerun-if-env-changed=LIBKHEPERA_DIR");
    if std::env::var_os("CARGO_FEATURE_LIBKHEPERA").is_some()
        && let Some(dir) = std::env::var_os("LIBKHEPERA_DIR")
    {
        println!("cargo:rustc-link-search=native={}", dir.to_string_lossy());
    }
}
