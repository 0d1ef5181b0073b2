//! The `trainer_node` node: see `pqm_nodes::trainer_node` (`trainer_node --help` lists its parameters and topics).

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    pqm_nodes::runtime::node::main(
        &pqm_nodes::trainer_node::spec(),
        pqm_nodes::trainer_node::run,
    )
}
