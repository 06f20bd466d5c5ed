//! Captures the git revision at build time (run.json provenance), so the binary never runs
//! `git` itself. Absent outside a git checkout.

fn main() {
    println!("cargo:rerun-if-changed=.git/HEAD");
    println!("cargo:rerun-if-changed=.git/refs");
    if let Ok(out) =
        std::process::Command::new("git").args(["rev-parse", "--short=12", "HEAD"]).output()
        && out.status.success()
    {
        let rev = String::from_utf8_lossy(&out.stdout).trim().to_string();
        println!("cargo:rustc-env=SQUALL_GIT_REVISION={rev}");
    }
}
