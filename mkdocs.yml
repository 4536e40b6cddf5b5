# The documentation site: `make docs` builds it with --strict (every warning is an error) into runs/site/.
site_name: gnncoord
site_description: "Team Coordination on Graphs with Risky Edges: exact solvers, RL environments and size-generalising GNN policies"
docs_dir: docs
site_dir: runs/site
# the build hook below is code for MkDocs, not a page; the results' raw data files stay downloadable
exclude_docs: |
  hooks.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - content.code.copy
    - search.suggest
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: Light mode

hooks:
  - docs/hooks.py

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.details

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_root_toc_entry: true
            heading_level: 2
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            show_if_no_docstring: true
            merge_init_into_class: true
            filters: ["!^_"]

# Broken references fail the build: a missing page, file or anchor is a warning, and strict makes it an error.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - The problem (SPEC): problem.md
  - Tutorials:
      - Train a policy: tutorials/train.md
      - Evaluate a policy: tutorials/evaluate.md
      - Add a solver: tutorials/add_solver.md
      - Run the benchmark on Ray: tutorials/ray_benchmark.md
  - Guides:
      - Training the GNN policy: training.md
      - The benchmark protocol: benchmark.md
      - Solver and environment benchmarks: benchmarks.md
      - "alns: adaptive LNS": alns.md
      - The mip model: mip_model.md
      - Decision points: decision_points.md
      - Decentralised execution: decentralised.md
      - Learning from search: learning_from_search.md
      - "Scale-out: local processes and Ray": scale_out.md
      - Size limits and memory: sizes.md
      - Animating plans: animation.md
  - Results:
      - results/index.md
      - The benchmark suite:
          - "The headline at 1 s (bench_tables_1s)": results/bench_tables_1s.md
          - "The headline at 10 s (bench_tables_10s)": results/bench_tables_10s.md
          - "alns and gnn-alns on unseen instances, steps judged from the tables (unseen_tables)": results/unseen_tables.md
          - "Its 1 s repeat (unseen_tables_repeat_1s)": results/unseen_tables_repeat_1s.md
          - "What a longer budget buys alns, 1 s to 60 s (bench_headroom)": results/bench_headroom.md
          - "The previous headline at 1 s, with eager offers beside (bench_offer_1s)": results/bench_offer_1s.md
          - "The previous headline at 10 s, with eager offers beside (bench_offer_10s)": results/bench_offer_10s.md
          - "alns's offer shares at 1 s (exp_offer_1s)": results/exp_offer_1s.md
          - "Lazy offers on unseen instances to 2,500 x 160 (unseen_offer)": results/unseen_offer.md
          - "The previous headline at 1 s, before the lazy offers (bench_start_1s)": results/bench_start_1s.md
          - "The previous headline at 10 s, before the lazy offers (bench_start_10s)": results/bench_start_10s.md
          - "The previous headline at 1 s, before the start fix (bench_rerun_1s)": results/bench_rerun_1s.md
          - "alns and gnn-alns at 10 s, rerun (bench_rerun_10s)": results/bench_rerun_10s.md
          - "The previous headline at 1 s (bench_effort_1s)": results/bench_effort_1s.md
          - "The headline at 10 s, both bandit rules (bench_bandit_ab_10s)": results/bench_bandit_ab_10s.md
          - "alns and gnn-alns at 1 s, effort rule (bench_bandit_1s)": results/bench_bandit_1s.md
          - "alns and gnn-alns at 10 s, effort rule (bench_bandit_10s)": results/bench_bandit_10s.md
          - "Unseen instances at 10 s, effort rule (unseen_bandit_10s)": results/unseen_bandit_10s.md
          - "bench_head_1s with alns and gnn-alns rerun (headline_1s)": results/headline_1s.md
          - "bench_head_10s with alns and gnn-alns rerun (headline_10s)": results/headline_10s.md
          - "The earlier headline at 1 s (bench_head_1s)": results/bench_head_1s.md
          - "The earlier headline at 10 s (bench_head_10s)": results/bench_head_10s.md
          - "An older headline at 1 s (bench_1s)": results/bench_1s.md
          - "The earlier benchmark at 10 s (bench_10s)": results/bench_10s.md
          - "alns at 10 s (bench_alns_10s)": results/bench_alns_10s.md
          - "alns at 60 s (bench_alns_60s)": results/bench_alns_60s.md
          - "The policy as an alns arm (bench_alns_arm_10s)": results/bench_alns_arm_10s.md
          - "The alns arm on local regions (bench_alns_arm_local_10s)": results/bench_alns_arm_local_10s.md
          - "focal at 10 s (bench_focal_10s)": results/bench_focal_10s.md
          - "Decision points at 1 s (bench_points_1s)": results/bench_points_1s.md
          - "Decision points at 10 s (bench_points_10s)": results/bench_points_10s.md
          - "Unseen instances at 10 s (unseen_10s)": results/unseen_10s.md
          - "Unseen instances at 1 s, learned methods (unseen_learned_1s)": results/unseen_learned_1s.md
          - "Unseen instances at 10 s, the policy in alns (unseen_learned_10s)": results/unseen_learned_10s.md
          - "The policy as an alns destroy arm (bench_alns_destroy_10s)": results/bench_alns_destroy_10s.md
          - "Work budget, run A (bench_work_a)": results/bench_work_a.md
          - "Work budget, run B (bench_work_b)": results/bench_work_b.md
          - "Work budget on Ray (bench_work_ray)": results/bench_work_ray.md
      - The hard regime:
          - "Every method at 1, 10, 60 s (hard_regime)": results/hard_regime.md
          - "With the policy (hard_regime_policy)": results/hard_regime_policy.md
          - "With the policy, repeat": results/hard_regime_policy_repeat.md
          - "One LNS core (hard_regime_lns_core)": results/hard_regime_lns_core.md
          - "Before one LNS core": results/hard_regime_lns_core_before.md
          - "LNS core before and after": results/hard_regime_lns_core_compare.md
          - "astar's exact frontier": results/astar_frontier.md
          - "mip on small instances": results/mip_small.md
      - The GNN policy:
          - Generalisation study: results/generalization.md
          - "Generalisation: broad model": results/broad/generalization.md
          - "Generalisation: wide model": results/wide/generalization.md
          - "Wide model on grids, best of 16": results/wide/grid_best_of_16.md
          - "Evaluation on data/": results/eval_data/table.md
          - "Evaluation on data/ (wide model)": results/eval_data_wide/table.md
          - "Evaluation on data/shifted/": results/eval_shifted/table.md
          - "Evaluation on data/shifted/ with LNS": results/eval_shifted_lns/table.md
          - "Evaluation on data/ with the risky guard": results/eval_data_guard/table.md
          - "Evaluation on data/shifted/ with the risky guard": results/eval_shifted_guard/table.md
          - "Evaluation on data/ with the walk cut": results/eval_data_cut/table.md
          - "Evaluation on data/shifted/ with the walk cut": results/eval_shifted_cut/table.md
          - "Evaluation on data/ with the walk cut and the support pass": results/eval_data_cut_support/table.md
          - "Evaluation on data/shifted/ with the walk cut and the support pass": results/eval_shifted_cut_support/table.md
          - "Greedy decodes under decode rules: risky guard, walk cut, support pass (decode_rules)": results/decode_rules.md
          - "Decode rules on four more sets of fresh draws (decode_rules_unseen)": results/decode_rules_unseen.md
          - "The support pass paired with the walk cut alone (decode_rules_support)": results/decode_rules_support.md
          - "Where greedy plans fall short of the optimum, with the cut (optimum_gaps)": results/optimum_gaps_cut.md
          - "Where greedy plans fall short of the optimum, with the cut and the support pass": results/optimum_gaps.md
          - "Where greedy plans fall short of the optimum on data/shifted/, with both passes": results/optimum_gaps_shifted.md
          - "The walk cut on complete greedy plans at scale (cut_points_w400)": results/cut_points_w400.md
          - "The walk cut on the greedy decodes at 1 s (cut_greedy_1s)": results/cut_greedy_1s.md
          - "The walk cut inside gnn-alns at 1 s (cut_alns_1s)": results/cut_alns_1s.md
          - "Where the greedy policy loses to naive on data/shifted/ (naive_losses_shifted)": results/naive_losses_shifted.md
          - "Where the greedy policy loses to naive on data/ (naive_losses_data)": results/naive_losses_data.md
          - "Evaluation of models/ppo_only": results/eval_ppo_only/table.md
          - Decision points: results/decision_points.md
          - "Inference engines: torch and numpy": results/inference_engines.md
          - Training seeds: results/training_seeds.md
          - "Training seeds: PPO-only counterparts": results/training_seeds_ppo_only.md
          - Expert iteration: results/expert_iteration.md
          - Rollout workers: results/rollout_workers.md
          - "Rollout workers: Ray actors": results/rollout_workers_ray.md
          - "Rollout workers: asynchronous": results/rollout_workers_async.md
          - "Training speed on an AMD EPYC machine": results/training_speed_epyc.md
          - "Training speed: two commits, alternating rounds": results/training_speed_ab.md
          - "Training speed: the same, half an hour later": results/training_speed_ab_second.md
          - "Training seeds: support demand": results/training_seeds_demand.md
          - "Depth pilot: 6 layers against 3 (quick preset)": results/depth_pilot.md
          - "The shipped recipe retrained, seeds 2 and 3": results/training_seeds_default_rerun.md
          - "Decode rules on the retrained seed 2": results/decode_rules_default_seed2.md
          - "Decode rules on the retrained seed 3": results/decode_rules_default_seed3.md
          - "Training seeds: fresh instances": results/training_seeds_unseen.md
          - "The two recipes at scale": results/recipe_scale.md
          - "763,904 large-graph steps: data/": results/finetune_1m/eval_data/table.md
          - "763,904 large-graph steps: data/shifted/": results/finetune_1m/eval_shifted/table.md
          - "763,904 large-graph steps at scale": results/finetune_1m/ckw_ft1m.md
          - "models/default at scale (the same run)": results/finetune_1m/ckw_default.md
          - "1M large-graph steps at scale": results/finetune_mixed/sc_ft1m.md
          - "1M large-graph steps: data/": results/finetune_mixed/ft1m_eval_data/table.md
          - "1M large-graph steps: data/shifted/": results/finetune_mixed/ft1m_eval_shifted/table.md
          - "Small graphs mixed back in, seed 1, at scale": results/finetune_mixed/sc_mix.md
          - "Mixed, seed 2, at scale": results/finetune_mixed/sc_mix_s2.md
          - "Mixed, seed 3, at scale": results/finetune_mixed/sc_mix_s3.md
          - "Mixed, seed 1: data/": results/finetune_mixed/mix_s1_eval_data/table.md
          - "Mixed, seed 1: data/shifted/": results/finetune_mixed/mix_s1_eval_shifted/table.md
          - "Mixed, seed 2: data/": results/finetune_mixed/mix_s2_eval_data/table.md
          - "Mixed, seed 2: data/shifted/": results/finetune_mixed/mix_s2_eval_shifted/table.md
          - "Mixed, seed 3: data/": results/finetune_mixed/mix_s3_eval_data/table.md
          - "Mixed, seed 3: data/shifted/": results/finetune_mixed/mix_s3_eval_shifted/table.md
          - "models/default at scale, 32 a cell": results/finetune_mixed/sc_default.md
          - "models/default against alns at 1 s": results/finetune_mixed/default_alns_1s.md
          - "models/finetune_mixed against alns at 1 s": results/finetune_mixed/mixed_alns_1s.md
          - "Training seeds: more PPO on large graphs": results/training_seeds_finetune_large.md
          - Decentralised execution: results/decentralised.md
          - "Policy speed": results/policy_speed.md
          - "Policy speed: default, after": results/policy_speed_default_plain.md
          - "Policy speed: default, before": results/policy_speed_before_default.md
          - "Policy speed: wide, before": results/policy_speed_before_wide.md
          - "Policy speed: wide, before (plain)": results/policy_speed_before_plain.md
      - The seed paper:
          - Table I: results/table1.md
          - "Table I: flat Q-learning start": results/ablation_qlearning_flat/table1.md
          - "Table I: seed budgets, JSG": results/table1_seed_budgets_jsg.md
          - "Table I: seed budgets, PPO-MLP": results/table1_seed_budgets_ppo-mlp.md
          - "Table I: seed budgets, Q-learning": results/table1_seed_budgets_qlearning.md
          - Seed learners: results/seed_learners.md
          - "Seed learners: seeds 50000+": results/seed_learners_dev_50000.md
          - "Seed learners: independent heads": results/seed_learners_independent_heads.md
          - "Seed learners: no exploring starts": results/seed_learners_without_exploring_starts.md
          - "Seed learners: no self-imitation": results/seed_learners_without_self_imitation.md
          - "General MLP on the seed's distribution": results/general_mlp_seed.md
          - "General MLP: hypotheses": results/general_mlp_hypotheses.md
          - "General MLP: hypotheses (sb3)": results/general_mlp_hypotheses_sb3.md
          - "General MLP: hypotheses at 5 nodes": results/general_mlp_hypotheses_n5.md
          - "General MLP: 6,600 s": results/general_mlp_seed_hours.md
          - "General MLP: edges": results/general_mlp_seed_h_edges.md
          - "General MLP: edges + entropy": results/general_mlp_seed_h_edges_entropy.md
          - "General MLP: edges + entropy, 30 min": results/general_mlp_seed_h_edges_entropy_30min.md
          - "General MLP: entropy": results/general_mlp_seed_h_entropy.md
          - "General MLP: exploring starts": results/general_mlp_seed_h_exploring.md
          - "General MLP: ladder set": results/general_mlp_seed_h_ladder.md
          - "General MLP: local": results/general_mlp_seed_h_local.md
          - "General MLP: local, 3 seeds": results/general_mlp_seed_h_local_3seeds.md
          - "General MLP: local + entropy": results/general_mlp_seed_h_local_entropy.md
          - "General MLP: local, hidden 256": results/general_mlp_seed_h_local_wide.md
          - "General MLP: 5 nodes, 3 seeds": results/general_mlp_seed_n5_3seeds.md
          - "General MLP: sb3 on local": results/general_mlp_seed_sb3_local.md
          - "General MLP: sb3 with entropy": results/general_mlp_seed_sb3_entropy.md
          - "General MLP on data/'s sets": results/general_mlp.md
          - "General MLP on data/'s sets, 20 min": results/general_mlp_20min.md
      - Scale-out:
          - "Local processes against Ray, 5 s": results/scale_out.md
          - "Local processes against Ray, 0.5 s": results/scale_out_short.md
  - API reference:
      - reference/index.md
      - Core: reference/core.md
      - Solvers: reference/solvers.md
      - Environments: reference/envs.md
      - The GNN policy: reference/policy.md
      - Training: reference/training.md
      - The seed's learners: reference/seed_learners.md
      - Registry, evaluation and commands: reference/evaluation.md
