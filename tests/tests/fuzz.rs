//! Property-based fuzzing of the real server over loopback: arbitrary CreatePack, Step and
//! ResetCells messages (NaN, infinities, huge and negative fields, wrong counts, unknown
//! enums) and mutations of the built-in parameter TOML. Whatever comes in, the answer is a
//! response without NaN or a status that is neither UNKNOWN nor INTERNAL (a panic or a
//! crash shows as one of those, or as UNAVAILABLE, also refused). Bounded in cases and in
//! wall time: each property stops starting cases after [`BUDGET`].

use battery_e2e::Server;
use battery_proto::v1 as pb;
use pb::plant_service_client::PlantServiceClient;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError, TestRunner};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};
use tonic::transport::Channel;
use tonic::Code;

/// Packs created and steps answered so far, to show that the cases reach the model.
static CREATED: AtomicUsize = AtomicUsize::new(0);
static STEPPED: AtomicUsize = AtomicUsize::new(0);

/// Wall time after which a property starts no more cases.
const BUDGET: Duration = Duration::from_secs(25);

/// Small limits, so that no accepted request costs the server more than a few ms.
const LIMITS: &[&str] = &[
    "--max-cells-per-pack",
    "64",
    "--max-packs",
    "32",
    "--max-cell-substeps-per-step",
    "20000",
];

/// A double from the edges as often as from the middle.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        Just(-0.0),
        Just(-1.0),
        Just(1e300),
        Just(-1e300),
        Just(5e-324),
        any::<f64>(),
        -10.0..10.0,
        0.0..1.0,
        0.0..150.0,
        250.0..350.0,
    ]
}

fn maybe() -> impl Strategy<Value = Option<f64>> {
    sometimes(wild())
}

/// Mostly unset: with a dozen optional fields, each set half the time, almost no request
/// would be valid and the cases would never reach a step.
fn sometimes<S: Strategy>(s: S) -> impl Strategy<Value = Option<S::Value>> {
    proptest::option::weighted(0.15, s)
}

fn range() -> impl Strategy<Value = pb::Range> {
    (wild(), wild()).prop_map(|(min, max)| pb::Range { min, max })
}

/// Any enum value, mostly a known one.
fn enum_value() -> impl Strategy<Value = i32> {
    prop_oneof![4 => 0..4, 1 => any::<i32>()]
}

fn initial() -> impl Strategy<Value = Option<pb::InitialConditions>> {
    use pb::initial_conditions::Kind;
    let cell = (
        sometimes(prop_oneof![
            wild().prop_map(pb::cell_initial::Start::Soc),
            wild().prop_map(pb::cell_initial::Start::OcvV),
        ]),
        maybe(),
    )
        .prop_map(|(start, temp_k)| pb::CellInitial { start, temp_k });
    let random = (
        sometimes(prop_oneof![
            range().prop_map(pb::random_initial::Start::Soc),
            range().prop_map(pb::random_initial::Start::OcvV),
        ]),
        sometimes(range()),
    )
        .prop_map(|(start, temp_k)| pb::RandomInitial { start, temp_k });
    sometimes(
        sometimes(prop_oneof![
            proptest::collection::vec(cell, 0..6)
                .prop_map(|cells| Kind::Fixed(pb::FixedInitial { cells })),
            random.prop_map(Kind::Random),
        ])
        .prop_map(|kind| pb::InitialConditions { kind }),
    )
}

fn ageing() -> impl Strategy<Value = Vec<pb::Ageing>> {
    let one = (wild(), wild(), maybe(), wild(), wild(), wild(), maybe()).prop_map(
        |(rn, rp, heat, li, amn, amp, diff)| pb::Ageing {
            film_resistance_n_ohm_m2: rn,
            film_resistance_p_ohm_m2: rp,
            heat_generation_factor: heat,
            lithium_inventory_loss: li,
            active_material_loss_n: amn,
            active_material_loss_p: amp,
            diffusivity_scale: diff,
        },
    );
    prop_oneof![3 => Just(vec![]), 1 => proptest::collection::vec(one, 1..3)]
}

/// Everything of a CreatePackRequest but its parameters.
fn create_request() -> impl Strategy<Value = pb::CreatePackRequest> {
    let size = (
        prop_oneof![4 => 1..8u32, 1 => 0..80u32, 1 => Just(u32::MAX)],
        sometimes(prop_oneof![wild(), 1.0..120.0]),
        prop_oneof![
            4 => Just(None),
            1 => Just(Some(pb::create_pack_request::Parameters::ParameterSet(
                "nmc-pouch".into()
            ))),
            1 =>
            "[a-z\\-]{0,12}"
                .prop_map(|s| Some(pb::create_pack_request::Parameters::ParameterSet(s))),
        ],
    );
    let limits = (
        sometimes(
            (maybe(), maybe()).prop_map(|(min_current_a, max_current_a)| pb::CurrentLimits {
                min_current_a,
                max_current_a,
            }),
        ),
        sometimes(
            (maybe(), maybe(), maybe(), any::<bool>()).prop_map(|(v, t, p, bms)| pb::Constraints {
                max_voltage_v: v,
                max_temp_k: t,
                min_plating_overpotential_v: p,
                bms_current_limit: bms,
            }),
        ),
        sometimes(
            (maybe(), maybe(), maybe(), maybe(), maybe(), maybe()).prop_map(
                |(step, v, t, fault, plating, lithium)| pb::RewardWeights {
                    step_reward: step,
                    voltage_weight_per_v: v,
                    temp_weight_per_k: t,
                    fault_reward: fault,
                    plating_weight_per_v: plating,
                    lithium_loss_weight_per_ah: lithium,
                },
            ),
        ),
        sometimes(
            (wild(), wild(), wild()).prop_map(|(v, t, s)| pb::MeasurementNoise {
                voltage_std_v: v,
                temp_std_k: t,
                soc_std: s,
            }),
        ),
        sometimes(
            (
                (enum_value(), enum_value(), enum_value(), enum_value()),
                (maybe(), maybe(), maybe(), maybe()),
            )
                .prop_map(|((sei, plating, site, on_reset), (x, c, rest, cutoff))| {
                    pb::Degradation {
                        sei,
                        plating,
                        plating_site: site,
                        acceleration: x,
                        on_reset,
                        discharge_c_rate: c,
                        rest_s: rest,
                        cutoff_voltage_v: cutoff,
                    }
                }),
        ),
    );
    let episode =
        (
            initial(),
            ageing(),
            sometimes(
                (wild(), wild(), wild()).prop_map(|(d, h, r)| pb::CellVariation {
                    diffusivity_scale_spread: d,
                    heat_generation_spread: h,
                    film_resistance_spread_ohm_m2: r,
                }),
            ),
            maybe(),
            maybe(),
            sometimes(any::<u32>()),
            enum_value(),
            any::<bool>(),
            (any::<u64>(), sometimes(any::<u32>()), enum_value()),
            sometimes(range()),
            (any::<bool>(), any::<bool>(), any::<bool>()),
            sometimes((0..6u32, enum_value(), enum_value(), wild()).prop_map(
                |(s, term, obs, k)| pb::Topology {
                    cells_per_string: s,
                    termination: term,
                    string_observation: obs,
                    coupling_conductance_w_per_k: k,
                },
            )),
        );
    (size, limits, episode).prop_map(
        |(
            (num_cells, control_step_s, parameters),
            (current_limits, constraints, reward, noise, degradation),
            (
                initial,
                ageing,
                variation,
                ambient_temp_k,
                soc_target,
                max_steps,
                observation,
                auto_reset,
                (seed, first_cell_index, model_form),
                ambient_temp_k_range,
                (observe_ambient, observe_capacity, land_on_soc_target),
                topology,
            ),
        )| pb::CreatePackRequest {
            num_cells,
            parameters,
            initial,
            ageing,
            variation,
            ambient_temp_k,
            control_step_s,
            current_limits,
            constraints,
            soc_target,
            max_steps,
            reward,
            observation,
            noise,
            auto_reset,
            seed,
            ambient_temp_k_range,
            observe_ambient,
            topology,
            first_cell_index,
            model_form,
            degradation,
            observe_capacity,
            land_on_soc_target,
        },
    )
}

/// What a case does with the pack it created.
#[derive(Debug, Clone)]
enum Op {
    /// Arbitrary currents, any count.
    Step(Vec<f64>),
    /// One current for every unit (the right count).
    StepAll(f64),
    /// Arbitrary cells (none: all) and initial conditions.
    Reset(Vec<u32>, Option<pb::InitialConditions>, i32),
}

fn ops() -> impl Strategy<Value = Vec<Op>> {
    let op = prop_oneof![
        proptest::collection::vec(wild(), 0..10).prop_map(Op::Step),
        prop_oneof![wild(), 0.0..120.0].prop_map(Op::StepAll),
        (
            proptest::collection::vec(prop_oneof![0..10u32, Just(u32::MAX)], 0..4),
            initial(),
            enum_value(),
        )
            .prop_map(|(cells, init, age)| Op::Reset(cells, init, age)),
    ];
    proptest::collection::vec(op, 0..6)
}

/// Fails the case on a status that means the server broke, or on NaN in `answer`'s text.
fn check<T: std::fmt::Debug>(
    what: &str,
    answer: &Result<T, tonic::Status>,
) -> Result<(), TestCaseError> {
    match answer {
        Err(s) => prop_assert!(
            !matches!(s.code(), Code::Unknown | Code::Internal | Code::Unavailable),
            "{what}: {s:?}"
        ),
        Ok(r) => {
            let text = format!("{r:?}");
            prop_assert!(!text.contains("NaN"), "{what}: NaN in {text}");
        }
    }
    Ok(())
}

/// Creates a pack from `req`, runs `ops` on it, and deletes it.
async fn exercise(
    mut c: PlantServiceClient<Channel>,
    req: pb::CreatePackRequest,
    ops: Vec<Op>,
) -> Result<(), TestCaseError> {
    let created = c.create_pack(req).await.map(|r| r.into_inner());
    check("CreatePack", &created)?;
    let Ok(created) = created else {
        return Ok(());
    };
    CREATED.fetch_add(1, Ordering::Relaxed);
    let info = created.info.expect("a created pack has its info");
    let units = if info.num_strings > 0 {
        info.num_strings
    } else {
        info.num_cells
    };
    for op in ops {
        match op {
            Op::Step(charge_current_a) => step(&mut c, &info.pack_id, charge_current_a).await?,
            Op::StepAll(current) => {
                step(&mut c, &info.pack_id, vec![current; units as usize]).await?
            }
            Op::Reset(cells, initial, age) => {
                let r = c
                    .reset_cells(pb::ResetCellsRequest {
                        pack_id: info.pack_id.clone(),
                        cells,
                        initial,
                        age,
                    })
                    .await
                    .map(|r| r.into_inner());
                check("ResetCells", &r)?;
            }
        }
    }
    let deleted = c
        .delete_pack(pb::DeletePackRequest {
            pack_id: info.pack_id,
        })
        .await;
    prop_assert!(deleted.is_ok(), "DeletePack: {deleted:?}");
    Ok(())
}

async fn step(
    c: &mut PlantServiceClient<Channel>,
    pack_id: &str,
    charge_current_a: Vec<f64>,
) -> Result<(), TestCaseError> {
    let r = c
        .step(pb::StepRequest {
            pack_id: pack_id.to_string(),
            charge_current_a,
        })
        .await
        .map(|r| {
            // Fault reasons are text about the state, not numbers of the response.
            let mut r = r.into_inner();
            r.faults.clear();
            r
        });
    if r.is_ok() {
        STEPPED.fetch_add(1, Ordering::Relaxed);
    }
    check("Step", &r)
}

/// Runs `cases` cases of `strategy` through `run` against one server, within [`BUDGET`].
fn fuzz<S: Strategy, F: std::future::Future<Output = Result<(), TestCaseError>>>(
    cases: u32,
    strategy: S,
    run: impl Fn(PlantServiceClient<Channel>, S::Value) -> F,
) {
    let server = Server::start(LIMITS);
    let rt = tokio::runtime::Runtime::new().expect("runtime");
    let client = rt.block_on(server.client());
    let started = Instant::now();
    let mut runner = TestRunner::new(Config {
        cases,
        failure_persistence: None,
        max_shrink_iters: 256,
        ..Config::default()
    });
    let ran = std::cell::Cell::new(0u32);
    let result = runner.run(&strategy, |value| {
        if started.elapsed() > BUDGET {
            return Ok(());
        }
        ran.set(ran.get() + 1);
        rt.block_on(run(client.clone(), value))
    });
    if let Err(e) = result {
        panic!("{e}");
    }
    println!(
        "{} cases in {:?} (so far {} packs created, {} steps answered)",
        ran.get(),
        started.elapsed(),
        CREATED.load(Ordering::Relaxed),
        STEPPED.load(Ordering::Relaxed)
    );
}

#[test]
fn arbitrary_messages_get_a_clean_answer() {
    fuzz(3000, (create_request(), ops()), |c, (req, ops)| {
        exercise(c, req, ops)
    });
}

/// The built-in parameter file, the base of every mutation.
const NMC_POUCH: &str = include_str!("../../model/params/nmc-pouch.toml");

/// One edit of a parameter file.
#[derive(Debug, Clone)]
enum Edit {
    /// Line `i`'s value becomes `value`.
    Value(usize, String),
    /// Line `i`'s number is scaled by 10^k.
    Scale(usize, i32),
    /// Line `i` is deleted.
    Delete(usize),
    /// Line `i` appears twice.
    Duplicate(usize),
    /// The text ends at byte `i`.
    Truncate(usize),
    /// A line of junk goes before line `i`.
    Insert(usize, String),
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    let value = prop_oneof![
        prop_oneof![
            Just("nan"),
            Just("inf"),
            Just("-inf"),
            Just("0"),
            Just("0.0"),
            Just("-1.0"),
            Just("1e308"),
            Just("-1e308"),
            Just("5e-324"),
            Just("\"valoen-reimers\""),
            Just("\"\""),
            Just("[1.0, 2.0]"),
            Just("{}"),
            Just("true"),
            Just(""),
        ]
        .prop_map(str::to_string),
        wild().prop_map(|v| format!("{v:e}")),
    ];
    let edit = prop_oneof![
        (any::<usize>(), value).prop_map(|(i, v)| Edit::Value(i, v)),
        (any::<usize>(), -40..40i32).prop_map(|(i, k)| Edit::Scale(i, k)),
        any::<usize>().prop_map(Edit::Delete),
        any::<usize>().prop_map(Edit::Duplicate),
        any::<usize>().prop_map(Edit::Truncate),
        (any::<usize>(), "[ -~]{0,30}").prop_map(|(i, s)| Edit::Insert(i, s)),
    ];
    proptest::collection::vec(edit, 1..4)
}

/// `text` (a TOML file) with `edits` applied in turn.
fn mutate(text: &str, edits: &[Edit]) -> String {
    mutate_lines(text, edits, " = ")
}

/// `text` with `edits` applied in turn, `separator` splitting a line into key and value.
fn mutate_lines(text: &str, edits: &[Edit], separator: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for edit in edits {
        let n = lines.len().max(1);
        match edit {
            Edit::Value(i, v) => {
                if let Some((key, _)) = lines.get(i % n).and_then(|l| l.split_once(separator)) {
                    lines[i % n] = format!("{key}{separator}{v}");
                }
            }
            Edit::Scale(i, k) => {
                if let Some((key, old)) = lines.get(i % n).and_then(|l| l.split_once(separator)) {
                    let (number, rest) = old.split_at(old.find(',').unwrap_or(old.len()));
                    if let Ok(x) = number.trim().parse::<f64>() {
                        lines[i % n] = format!("{key}{separator}{:e}{rest}", x * 10f64.powi(*k));
                    }
                }
            }
            Edit::Delete(i) if !lines.is_empty() => {
                lines.remove(i % n);
            }
            Edit::Duplicate(i) if !lines.is_empty() => {
                let l = lines[i % n].clone();
                lines.insert(i % n, l);
            }
            Edit::Truncate(i) => {
                let mut whole = lines.join("\n");
                let mut cut = i % (whole.len() + 1);
                while !whole.is_char_boundary(cut) {
                    cut -= 1;
                }
                whole.truncate(cut);
                lines = whole.lines().map(str::to_string).collect();
            }
            Edit::Insert(i, junk) => lines.insert(i % n, junk.clone()),
            Edit::Delete(_) | Edit::Duplicate(_) => {}
        }
    }
    lines.join("\n")
}

#[test]
fn mutated_parameter_files_get_a_clean_answer() {
    let strategy = (edits(), 1..5u32, 0.0..120.0f64);
    fuzz(2000, strategy, |c, (edits, num_cells, current)| {
        let req = pb::CreatePackRequest {
            num_cells,
            parameters: Some(pb::create_pack_request::Parameters::ParametersToml(mutate(
                NMC_POUCH, &edits,
            ))),
            control_step_s: Some(30.0),
            ..Default::default()
        };
        exercise(
            c,
            req,
            vec![
                Op::StepAll(current),
                Op::StepAll(current),
                Op::Reset(vec![], None, 0),
            ],
        )
    });
}

/// A BPX cell (Chen2020's values, our own export of PyBaMM's set), the base of the BPX
/// mutations.
const CHEN2020_BPX: &str = include_str!("../../model/tests/data/chen2020_bpx.json");

/// Expressions an attacker might send: deep nesting, long chains, huge numbers, calls the
/// model does not allow, and plain junk.
fn hostile_expression() -> impl Strategy<Value = String> {
    prop_oneof![
        (1..200_000usize).prop_map(|n| format!("{}x{}", "(".repeat(n), ")".repeat(n))),
        (1..200_000usize).prop_map(|n| format!("{}x", "-".repeat(n))),
        (1..20_000usize).prop_map(|n| vec!["x"; n].join("**")),
        (1..20_000usize).prop_map(|n| vec!["exp(x)"; n].join("*")),
        Just("1e400 * x".to_string()),
        Just("x / (x - x)".to_string()),
        Just("sqrt(x)".to_string()),
        Just("__import__('os')".to_string()),
        "[ -~]{0,64}",
    ]
}

#[test]
fn mutated_bpx_files_get_a_clean_answer() {
    let value = prop_oneof![
        4 => edits().prop_map(|e| (e, None)),
        1 => hostile_expression().prop_map(|x| (vec![], Some(x))),
    ];
    fuzz(
        400,
        (value, 1..4u32, 0.0..12.0f64),
        |c, ((edits, expression), num_cells, current)| {
            let mut text = mutate_lines(CHEN2020_BPX, &edits, ": ");
            if let Some(x) = expression {
                // The negative electrode's OCP, an expression in the file, becomes `x`.
                let mut bpx: serde_json::Value =
                    serde_json::from_str(CHEN2020_BPX).expect("the fixture is JSON");
                bpx["Parameterisation"]["Negative electrode"]["OCP [V]"] = x.into();
                text = bpx.to_string();
            }
            let req = pb::CreatePackRequest {
                num_cells,
                parameters: Some(pb::create_pack_request::Parameters::ParametersBpxJson(text)),
                control_step_s: Some(30.0),
                ..Default::default()
            };
            exercise(
                c,
                req,
                vec![Op::StepAll(current), Op::Reset(vec![], None, 0)],
            )
        },
    );
}
