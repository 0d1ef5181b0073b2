//! A managed trainer_node (`managed:=true`), driven through its
//! `~/change_state` and `~/get_state` as a lifecycle manager drives it: it
//! trains and publishes weights only while active.

use super::*;
use pqm_msgs::lifecycle_msgs::{state, transition, Transition};
use pqm_nodes::runtime::lifecycle::{
    ChangeStateRequest, ChangeStateResponse, EmptyRequest, GetStateResponse,
};
use pqm_nodes::runtime::node::RosNode;
use ros2_client::{Client, Name, ServiceTypeName};

/// The lifecycle services of one node, as a manager calls them.
struct Manager {
    change: Client<ChangeStateRequest, ChangeStateResponse>,
    get: Client<EmptyRequest, GetStateResponse>,
}

impl Manager {
    fn new(peer: &mut RosNode, node: &str) -> Self {
        let qos = topics::reliable(10);
        let mapping = peer.service_mapping();
        let name = |srv: &str| Name::new(&format!("/{node}"), srv).unwrap();
        let ros2 = peer.ros2();
        let change = ros2
            .create_client(
                mapping,
                &name("change_state"),
                &ServiceTypeName::new("lifecycle_msgs", "ChangeState"),
                qos.clone(),
                qos.clone(),
            )
            .unwrap();
        let get = ros2
            .create_client(
                mapping,
                &name("get_state"),
                &ServiceTypeName::new("lifecycle_msgs", "GetState"),
                qos.clone(),
                qos,
            )
            .unwrap();
        Self { change, get }
    }

    /// Takes the transition `id` (or, with id 0, the one labelled `label`):
    /// whether the node took it.
    fn change(&self, peer: &mut RosNode, id: u8, label: &str) -> bool {
        let request = ChangeStateRequest {
            transition: Transition {
                id,
                label: label.into(),
            },
        };
        let ros2 = &*peer.ros2();
        within_20_s(async {
            self.change.wait_for_service(ros2).await;
            let id = self.change.async_send_request(request).await.unwrap();
            self.change.async_receive_response(id).await.unwrap()
        })
        .success
    }

    fn state(&self, peer: &mut RosNode) -> u8 {
        let ros2 = &*peer.ros2();
        within_20_s(async {
            self.get.wait_for_service(ros2).await;
            let id = self
                .get
                .async_send_request(EmptyRequest::default())
                .await
                .unwrap();
            self.get.async_receive_response(id).await.unwrap()
        })
        .current_state
        .id
    }
}

fn within_20_s<T>(f: impl std::future::Future<Output = T>) -> T {
    smol::block_on(smol::future::or(f, async {
        smol::Timer::after(Duration::from_secs(20)).await;
        panic!("no answer from the lifecycle service within 20 s")
    }))
}

/// Unconfigured and inactive: transitions keep coming and no weights go
/// out; active: it trains and publishes new versions; deactivated: silent
/// again; shutdown: the process exits 0.
#[test]
fn a_managed_trainer_trains_and_publishes_weights_only_while_active() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let mut args = QUICK_TRAINER.to_vec();
    args.extend(["-p", "managed:=true"]);
    let mut trainer = tiny_trainer(domain, d, &args);
    let mut peer = peer(domain);
    let transitions = peer
        .publisher::<TransitionBatch>(&topics::TRANSITIONS)
        .unwrap();
    let weights = peer.subscription::<WeightsChunk>(&topics::WEIGHTS).unwrap();
    let manager = Manager::new(&mut peer, "trainer_node");
    let mut seq = 0;
    // Episodes for `secs`; the weight chunks that came meanwhile.
    let mut feed = |secs: f64| -> Vec<u64> {
        let deadline = Instant::now() + Duration::from_secs_f64(secs);
        let mut versions = Vec::new();
        while Instant::now() < deadline {
            transitions.publish(batch("s", seq, 5)).unwrap();
            seq += 1;
            std::thread::sleep(Duration::from_millis(100));
            while let Ok(Some((c, _))) = weights.take() {
                versions.push(c.version);
            }
        }
        versions
    };

    assert_eq!(manager.state(&mut peer), state::UNCONFIGURED);
    assert_eq!(feed(1.5), Vec::<u64>::new(), "weights while unconfigured");
    assert!(manager.change(&mut peer, transition::CONFIGURE, ""));
    assert_eq!(manager.state(&mut peer), state::INACTIVE);
    assert_eq!(feed(2.0), Vec::<u64>::new(), "weights while inactive");

    assert!(manager.change(&mut peer, transition::ACTIVATE, ""));
    assert_eq!(manager.state(&mut peer), state::ACTIVE);
    let mut published = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while published.iter().collect::<BTreeSet<_>>().len() < 2 && Instant::now() < deadline {
        published.extend(feed(0.5));
    }
    let versions: BTreeSet<u64> = published.into_iter().collect();
    assert!(
        versions.len() >= 2,
        "active: versions {versions:?}\n{}",
        trainer.log()
    );

    assert!(manager.change(&mut peer, transition::DEACTIVATE, ""));
    assert_eq!(manager.state(&mut peer), state::INACTIVE);
    // What was on its way when the answer came may still arrive.
    std::thread::sleep(Duration::from_millis(500));
    while let Ok(Some(_)) = weights.take() {}
    assert_eq!(feed(2.0), Vec::<u64>::new(), "weights after deactivate");

    assert!(manager.change(&mut peer, 0, "shutdown"));
    let status = trainer.wait(Duration::from_secs(10));
    assert!(
        status.is_some_and(|s| s.success()),
        "after shutdown: {status:?}\n{}",
        trainer.tail(10)
    );
}
