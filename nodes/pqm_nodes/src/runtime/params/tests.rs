//! Tests of `params`.

use super::*;

/// Each node's file in `params/` documents every parameter the node
/// declares, with its default, and nothing else; the suite files
/// resolve for every node they configure.
#[test]
fn the_params_files_match_the_nodes_declarations() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../params");
    let nodes = [
        (crate::fetch_sim::spec(), "fetch_sim"),
        (crate::pqm_node::spec(), "pqm_node"),
        (crate::aimer_node::spec(), "aimer_node"),
        (crate::trainer_node::spec(), "trainer_node"),
    ];
    for (spec, file) in &nodes {
        let path = dir.join(format!("{file}.yaml"));
        let fqn = format!("/{}", spec.name);
        let written: Vec<String> = read_params_file(&path, &fqn)
            .unwrap()
            .into_iter()
            .map(|e| e.name)
            .collect();
        let files = [path.clone()];
        let sources = ParamSources {
            files: &files,
            overrides: &[],
        };
        let declared = spec.all_params();
        let (params, warnings) = Params::resolve(&declared, &fqn, &sources)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(warnings.is_empty(), "{warnings:?}");
        for p in &declared {
            assert!(
                written.iter().any(|n| n == p.name),
                "{} does not document `{}`",
                path.display(),
                p.name
            );
            assert_eq!(
                params.get(p.name),
                &p.default,
                "{}: `{}` is not the default",
                path.display(),
                p.name
            );
        }
    }
    for (suite, fqns) in [
        (
            "suite.yaml",
            ["/fetch_sim", "/pqm_node", "/aimer_reach", "/trainer_node"],
        ),
        (
            "serve_push.yaml",
            ["/fetch_sim", "/pqm_node", "/aimer_push", "/trainer_node"],
        ),
    ] {
        let files = [dir.join(suite)];
        for fqn in fqns {
            let (spec, _) = nodes
                .iter()
                .find(|(s, _)| {
                    fqn.ends_with(s.name) || fqn.starts_with("/aimer") && s.name == "aimer_node"
                })
                .unwrap();
            let sources = ParamSources {
                files: &files,
                overrides: &[],
            };
            Params::resolve(&spec.all_params(), fqn, &sources)
                .unwrap_or_else(|e| panic!("{suite} for {fqn}: {e}"));
        }
    }
}

fn specs() -> Vec<ParamSpec> {
    vec![
        ParamSpec::new(
            "rate_hz",
            ParameterValue::Double(25.0),
            Range::Double(0.1, 1000.0),
            "control rate",
        ),
        ParamSpec::new(
            "task",
            ParameterValue::String("push".into()),
            Range::OneOf(&["reach", "push"]),
            "task",
        ),
        ParamSpec::new(
            "episodes",
            ParameterValue::Integer(10),
            Range::Int(1, 100),
            "episodes",
        ),
        ParamSpec::new(
            "train.noise",
            ParameterValue::Double(0.2),
            Range::Double(0.0, 1.0),
            "noise",
        ),
    ]
}

fn file(text: &str) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("p.yaml");
    std::fs::write(&p, text).unwrap();
    (dir, p)
}

#[test]
fn files_then_overrides_with_wildcards_and_nesting() {
    let (_d, p) = file(
        "/**:\n  ros__parameters:\n    rate_hz: 10\n    episodes: 5\nsim:\n  ros__parameters:\n    episodes: 7\n    train:\n      noise: 0.5\nother:\n  ros__parameters:\n    episodes: 99\n",
    );
    let files = [p];
    let overrides = [("task".to_string(), "reach".to_string())];
    let (params, warnings) = Params::resolve(
        &specs(),
        "/sim",
        &ParamSources {
            files: &files,
            overrides: &overrides,
        },
    )
    .unwrap();
    assert!(warnings.is_empty(), "{warnings:?}");
    assert_eq!(params.f64("rate_hz"), 10.0); // an integer is a fine double
    assert_eq!(params.i64("episodes"), 7); // the node's section beats /**
    assert_eq!(params.f64("train.noise"), 0.5);
    assert_eq!(params.str("task"), "reach");
    assert_eq!(params.source("task"), "-p");
}

#[test]
fn bad_values_name_the_parameter_and_the_allowed_range() {
    let (_d, p) = file("sim:\n  ros__parameters:\n    rate_hz: -3.0\n");
    let files = [p];
    let err = Params::resolve(
        &specs(),
        "/sim",
        &ParamSources {
            files: &files,
            overrides: &[],
        },
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("`rate_hz`") && err.contains("-3.0") && err.contains("0.1..=1000"),
        "{err}"
    );
    let run = |k: &str, v: &str| {
        Params::resolve(
            &specs(),
            "/sim",
            &ParamSources {
                files: &[],
                overrides: &[(k.into(), v.into())],
            },
        )
        .unwrap_err()
        .to_string()
    };
    let e = run("task", "slide");
    assert!(e.contains("`task`") && e.contains("reach, push"), "{e}");
    let e = run("episodes", "many");
    assert!(e.contains("`episodes`") && e.contains("integer"), "{e}");
    let e = run("nope", "1");
    assert!(e.contains("no parameter `nope`"), "{e}");
    let e = run("rate_hz", ".nan");
    assert!(e.contains("`rate_hz`") && e.contains("finite"), "{e}");
}

#[test]
fn unknown_names_in_files_warn_and_missing_files_fail() {
    // The node's own section warns; `/**` holds other nodes' names too.
    let (_d, p) = file(
        "/**:\n  ros__parameters:\n    hidden: [64]\nsim:\n  ros__parameters:\n    colour: blue\n",
    );
    let files = [p];
    let (_, warnings) = Params::resolve(
        &specs(),
        "/sim",
        &ParamSources {
            files: &files,
            overrides: &[],
        },
    )
    .unwrap();
    assert!(
        warnings.len() == 1 && warnings[0].contains("`colour`"),
        "{warnings:?}"
    );
    let missing = [std::path::PathBuf::from("/nonexistent/params.yaml")];
    let err = Params::resolve(
        &specs(),
        "/sim",
        &ParamSources {
            files: &missing,
            overrides: &[],
        },
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("/nonexistent/params.yaml"), "{err}");
    let (_d2, bad) = file("sim: [1, 2\n");
    let files = [bad];
    let err = Params::resolve(
        &specs(),
        "/sim",
        &ParamSources {
            files: &files,
            overrides: &[],
        },
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("not valid YAML"), "{err}");
}

#[test]
fn namespaced_nodes_match_their_fully_qualified_name() {
    let (_d, p) = file(
        "/robot1/sim:\n  ros__parameters:\n    episodes: 3\nsim:\n  ros__parameters:\n    episodes: 4\n",
    );
    let files = [p];
    let src = ParamSources {
        files: &files,
        overrides: &[],
    };
    let (params, _) = Params::resolve(&specs(), "/robot1/sim", &src).unwrap();
    // Both sections name this node; the later one in the file wins.
    assert_eq!(params.i64("episodes"), 4);
    let (params, _) = Params::resolve(&specs(), "/robot2/other", &src).unwrap();
    assert_eq!(params.i64("episodes"), 10);
}

crate::declare_params! {
    /// Every type a declared struct may hold.
    struct Example {
        /// a path
        dir: String = "runs/x", Range::Any;
        /// on or off,
        /// said over two lines
        on: bool = true, Range::Any;
        /// a count
        count: usize = 20usize, Range::Int(1, 100);
        /// a big count
        steps: u64 = 7u64, Range::Int(0, 1_000);
        /// a rate
        rate: f64 = 0.5, Range::Double(0.0, 1.0), dynamic;
        /// metres, an f32 in the learner
        metres: f32 = 0.05f32, Range::Double(0.0, 10.0);
        /// layers
        layers: Vec<usize> = vec![64usize, 64], Range::Int(1, 8192);
        /// names
        names: Vec<String> = Vec::new(), Range::OneOf(&["a", "b"]);
    }
}

/// A struct declared once gives the table the node declares (names,
/// ROS 2 types, defaults, ranges, descriptions, dynamic or not) and reads
/// the resolved values back, overrides and all.
#[test]
fn a_declared_struct_is_its_parameter_table_and_reads_back_typed() {
    let specs = Example::specs();
    let names: Vec<_> = specs.iter().map(|s| s.name).collect();
    assert_eq!(
        names,
        ["dir", "on", "count", "steps", "rate", "metres", "layers", "names"]
    );
    let types: Vec<_> = specs.iter().map(|s| s.type_name()).collect();
    assert_eq!(
        types,
        [
            "string",
            "bool",
            "integer",
            "integer",
            "double",
            "double",
            "integer[]",
            "string[]"
        ]
    );
    assert_eq!(specs[1].description, "on or off, said over two lines");
    assert_eq!(
        specs[5].default,
        ParameterValue::Double(0.05),
        "the f32's decimal"
    );
    assert_eq!(
        specs.iter().map(|s| s.read_only).collect::<Vec<_>>(),
        [true, true, true, true, false, true, true, true]
    );
    let (params, _) = Params::resolve(&specs, "/example", &ParamSources::default()).unwrap();
    assert_eq!(
        Example::read(&params),
        Example {
            dir: "runs/x".into(),
            on: true,
            count: 20,
            steps: 7,
            rate: 0.5,
            metres: 0.05,
            layers: vec![64, 64],
            names: Vec::new(),
        }
    );
    let overrides = [
        ("count".to_string(), "3".to_string()),
        ("metres".to_string(), "1.5".to_string()),
        ("layers".to_string(), "[8]".to_string()),
        ("names".to_string(), "[b]".to_string()),
    ];
    let sources = ParamSources {
        files: &[],
        overrides: &overrides,
    };
    let (params, _) = Params::resolve(&specs, "/example", &sources).unwrap();
    let read = Example::read(&params);
    assert_eq!(
        (read.count, read.metres, read.layers, read.names),
        (3, 1.5, vec![8], vec!["b".to_string()])
    );
    // The declared range still holds.
    let bad = [("count".to_string(), "0".to_string())];
    let sources = ParamSources {
        files: &[],
        overrides: &bad,
    };
    let err = Params::resolve(&specs, "/example", &sources)
        .unwrap_err()
        .to_string();
    assert!(err.contains("count") && err.contains("1..=100"), "{err}");
}
