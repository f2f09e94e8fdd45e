//! The Python interpreter of the client-conformance tests.

/// `FLY0_PYTHON`, checked to import `module`; the test fails (never skips)
/// without it, naming the install step.
pub fn python_with(module: &str) -> String {
    let python = match std::env::var("FLY0_PYTHON") {
        Ok(python) if !python.is_empty() => python,
        _ => panic!(
            "FLY0_PYTHON is not set: run ./ci.sh or set FLY0_PYTHON to a python with \
             {module} (pip install -r tools/python-requirements.txt)"
        ),
    };
    let imports = std::process::Command::new(&python)
        .args(["-c", &format!("import {module}")])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        imports,
        "{python} cannot import {module}: pip install -r tools/python-requirements.txt"
    );
    python
}
