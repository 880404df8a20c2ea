//! Finding the project's Python environment for the embedded interpreter.

use std::path::{Path, PathBuf};

/// The command that installs what the bridge needs; every "missing" error names it.
pub const SETUP_COMMAND: &str = "./setup.sh";

/// Environment variable naming the Python venv to use (default: the nearest `.venv`).
pub const VENV_ENV: &str = "COI_VENV";

/// The venv the embedded interpreter loads packages from.
#[derive(Debug, Clone)]
pub struct PythonEnv {
    /// Root of the venv (holds `pyvenv.cfg`).
    pub root: PathBuf,
}

impl PythonEnv {
    /// `$COI_VENV` if set, else the first `.venv` found walking up from the working directory
    /// and from the executable's directory.
    pub fn locate() -> Result<Self, String> {
        if let Some(dir) = std::env::var_os(VENV_ENV) {
            let root = PathBuf::from(dir);
            return if root.join("pyvenv.cfg").is_file() {
                Ok(Self { root })
            } else {
                Err(format!(
                    "{VENV_ENV}={} is not a Python venv; run {SETUP_COMMAND}",
                    root.display()
                ))
            };
        }
        let starts = [
            std::env::current_dir().ok(),
            std::env::current_exe()
                .ok()
                .and_then(|p| p.parent().map(Path::to_path_buf)),
        ];
        for start in starts.into_iter().flatten() {
            for dir in start.ancestors() {
                let root = dir.join(".venv");
                if root.join("pyvenv.cfg").is_file() {
                    return Ok(Self { root });
                }
            }
        }
        Err(format!(
            "no Python venv found (set {VENV_ENV} or create .venv); run {SETUP_COMMAND}"
        ))
    }

    /// Python source that makes the interpreter see this venv's packages and no others.
    pub fn activation_code(&self) -> String {
        format!(
            r#"
import glob, site, sys
_found = glob.glob({root:?} + "/lib/python%d.%d/site-packages" % sys.version_info[:2])
if not _found:
    raise ModuleNotFoundError(
        "venv {root} has no site-packages for Python %d.%d" % sys.version_info[:2],
        name="crafter")
sys.path[:] = [p for p in sys.path if not p.endswith("site-packages")]
site.addsitedir(_found[0])
"#,
            root = self.root.display().to_string()
        )
    }
}
