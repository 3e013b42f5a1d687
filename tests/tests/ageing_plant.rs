//! Packs whose cells age, over the real server: the degradation option, the age columns of
//! the measurements, resets that keep or clear a cell's age or cycle it, and bad values.

use battery_e2e::Server;
use battery_model::Model;
use battery_plant::{convert, Pack};
use battery_proto::v1 as pb;
use std::sync::Arc;
use tonic::Code;

/// A pack of `num_cells` built-in cells with both side reactions on, 100x physics.
fn ageing_pack(num_cells: u32, on_reset: pb::AgeOnReset) -> pb::CreatePackRequest {
    pb::CreatePackRequest {
        num_cells,
        control_step_s: Some(60.0),
        auto_reset: true,
        observation: pb::ObservationMode::Full as i32,
        reward: Some(pb::RewardWeights {
            lithium_loss_weight_per_ah: Some(-1e3),
            ..Default::default()
        }),
        degradation: Some(pb::Degradation {
            sei: pb::SeiLaw::ReactionLimited as i32,
            plating: pb::PlatingLaw::PartiallyReversible as i32,
            acceleration: Some(100.0),
            on_reset: on_reset as i32,
            ..Default::default()
        }),
        ..Default::default()
    }
}

#[tokio::test]
async fn an_ageing_pack_steps_cycles_and_resets_as_in_process() {
    let server = Server::start(&[]);
    let mut c = server.client().await;
    let req = ageing_pack(2, pb::AgeOnReset::Cycle);
    let created = c.create_pack(req.clone()).await.unwrap().into_inner();
    let info = created.info.unwrap();
    let d = info.degradation.unwrap();
    assert_eq!(d.sei, pb::SeiLaw::ReactionLimited as i32);
    assert_eq!(d.plating_site, pb::PlatingSite::Separator as i32);
    assert_eq!(d.on_reset, pb::AgeOnReset::Cycle as i32);
    assert_eq!(
        (
            d.acceleration,
            d.discharge_c_rate,
            d.rest_s,
            d.cutoff_voltage_v
        ),
        (Some(100.0), Some(1.0), Some(600.0), Some(3.0))
    );
    assert_eq!(info.lithium_loss_weight_per_ah, -1e3);
    assert_eq!((info.state_size, info.observation_size), (64, 64));
    let m = created.measurements.unwrap();
    assert_eq!(m.capacity_ah.len(), 2);
    assert_eq!(m.lithium_lost_ah, vec![0.0, 0.0]);

    // The server answers what the same pack answers in-process, through its own cycles.
    let nmc_pouch = Arc::new(Model::nmc_pouch());
    let mut local = Pack::new(convert::pack_config(&req, &nmc_pouch).unwrap()).unwrap();
    let current = info.one_c_current_a * 1.5;
    let mut cycles = 0;
    for _ in 0..120 {
        let r = c
            .step(pb::StepRequest {
                pack_id: info.pack_id.clone(),
                charge_current_a: vec![current; 2],
            })
            .await
            .unwrap()
            .into_inner();
        let expected =
            convert::step_response(&info.pack_id, 64, local.step(&[current; 2]).unwrap());
        assert_eq!(
            pb::StepResponse {
                timing: None,
                ..r.clone()
            },
            expected
        );
        cycles += usize::from(!r.reset_cells.is_empty());
    }
    assert!(cycles >= 3, "{cycles} cycles in 120 steps");

    // ResetCells: KEEP keeps the lithium lost; FRESH clears it; the pack's CYCLE by default.
    let reset = |age: pb::AgeOnReset| pb::ResetCellsRequest {
        pack_id: info.pack_id.clone(),
        cells: vec![1],
        initial: None,
        age: age as i32,
    };
    let kept = c
        .reset_cells(reset(pb::AgeOnReset::Keep))
        .await
        .unwrap()
        .into_inner();
    let lost = kept.measurements.unwrap().lithium_lost_ah[0];
    assert!(lost > 0.0);
    let cycled = c
        .reset_cells(reset(pb::AgeOnReset::Unspecified))
        .await
        .unwrap()
        .into_inner();
    let m = cycled.measurements.unwrap();
    assert_ne!(
        m.lithium_lost_ah[0], lost,
        "the pack's cycle ran and aged the cell"
    );
    let fresh = c
        .reset_cells(reset(pb::AgeOnReset::Fresh))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(fresh.measurements.unwrap().lithium_lost_ah, vec![0.0]);
}

#[tokio::test]
async fn bad_ageing_values_get_invalid_argument_naming_the_field() {
    let server = Server::start(&[]);
    let mut c = server.client().await;
    type Edit = Box<dyn Fn(&mut pb::CreatePackRequest)>;
    let cases: Vec<(Edit, &str)> = vec![
        (
            Box::new(|r| r.degradation.as_mut().unwrap().acceleration = Some(f64::NAN)),
            "degradation.acceleration",
        ),
        (
            Box::new(|r| r.degradation.as_mut().unwrap().sei = 17),
            "degradation.sei",
        ),
        (
            Box::new(|r| r.degradation.as_mut().unwrap().on_reset = -3),
            "degradation.on_reset",
        ),
        (
            Box::new(|r| r.degradation.as_mut().unwrap().discharge_c_rate = Some(0.0)),
            "degradation.discharge_c_rate",
        ),
        (
            Box::new(|r| r.degradation.as_mut().unwrap().rest_s = Some(f64::INFINITY)),
            "degradation.rest_s",
        ),
        (
            Box::new(|r| r.degradation.as_mut().unwrap().cutoff_voltage_v = Some(5.0)),
            "degradation.cutoff_voltage_v",
        ),
        (
            Box::new(|r| {
                r.reward.as_mut().unwrap().lithium_loss_weight_per_ah = Some(2.0);
            }),
            "reward.lithium_loss_weight_per_ah",
        ),
    ];
    for (edit, field) in cases {
        let mut req = ageing_pack(1, pb::AgeOnReset::Keep);
        edit(&mut req);
        let status = c.create_pack(req).await.unwrap_err();
        assert_eq!(status.code(), Code::InvalidArgument, "{field}: {status:?}");
        assert!(
            status.message().contains(field),
            "{field}: {}",
            status.message()
        );
    }
    let info = c
        .create_pack(ageing_pack(1, pb::AgeOnReset::Keep))
        .await
        .unwrap()
        .into_inner()
        .info
        .unwrap();
    let status = c
        .reset_cells(pb::ResetCellsRequest {
            pack_id: info.pack_id,
            age: 9,
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    assert!(status.message().contains("age"), "{}", status.message());
}
