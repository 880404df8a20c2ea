//! Embeds the Python library directory as an rpath, so the binary finds `libpython` of the
//! interpreter it was built against without `LD_LIBRARY_PATH`.
fn main() {
    let config = pyo3_build_config::get();
    if let Some(dir) = &config.lib_dir {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
