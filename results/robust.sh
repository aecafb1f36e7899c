#!/usr/bin/env bash
# Domain-randomised runs for robust actors, with the algorithm and settings of each env's shipped default,
# resumable (results/train.sh; rerun to continue). The ranges cover the robustness matrix's perturbations each
# actor must hold (docs/robustness.md), a little beyond.
#   Hopper-v5:      TD3, the paper settings; action delay 0-2 steps, friction x 0.8-1.4, mass x 0.75-1.2
#                   (held: 2-step delay, friction x 1.3, mass x 0.8), and the actor reads its last two
#                   commands (action_history 2)
#   Hopper-v5-memoryless: the same without the action history (the comparison run)
#   Hopper-v5-sticky: the same with friction x 0.9-1.5 and mass x 0.75-1.1: the shipped actor falls from
#                   friction x 1.2 on, where most of these training episodes are
#   Hopper-v5-friction1.3: the paper settings on friction x 1.3 ground only, 1M steps: how well a hopper
#                   trained for that ground alone does there (the bound for the matrix's friction x 1.3 row)
#   Hopper-v5-finetuned: the Hopper-v5 run's randomisation and action history, started (init_from) from the
#                   friction-x1.3 run's 330k checkpoint, which hops on that ground (FROM= names another)
#   Hopper-v5-finetuned-sticky: the same start with friction x 1.0-1.5 (the fine-tuned run forgets x 1.3)
#   Hopper-v5-finetuned-wide: friction x 0.7-1.5, started from the sticky run's 160k checkpoint (Hopper-v5-dr)
#   Hopper-v5-finetuned-seeing: Hopper-v5-finetuned-sticky, and the actor also reads its last observation
#                   (observation_history 1, zero weights at the start), which shows which past command drove
#                   the last step: one change, measured against that run
#   Hopper-v5-shipped-friction1.3: stage 1 from the fastest gait there is, the shipped default actor (an actor
#                   only: fresh critics learn its value for 20k updates first, critic_warmup), on friction x 1.3
#                   ground only; the other stage-1 gaits hop 11-12 % slower on nominal ground; STEPS (300k)
#   Hopper-v5-shipped-friction1.3-gentle: the same with a 10x smaller actor learning rate (1e-4) after a 50k-update
#                   warm-up: at 1e-3 the first actor updates on the fresh critics' gradients undo the gait
#   Hopper-v5-shipped-nominal: the warm-up on the ground the actor was trained for, where it hops (on friction
#                   x 1.3 it falls within ~270 steps): do critics learnt from its own gait keep it once the actor
#                   trains? 100k steps, 50k-update warm-up
#   Hopper-v5-shipped-nominal-long: the same with a 200k-update warm-up, 300k steps: after 50k the critics'
#                   mean Q is still rising (254; 353 after 200k)
#   Hopper-v5-shipped-anchored: Hopper-v5-shipped-friction1.3 with the actor anchored to the shipped one
#                   (actor_anchor 0.4, TD3+BC's weight) after a 100k-update warm-up: without it the first few
#                   thousand actor updates undo the gait even after a 200k-update warm-up
#   Hopper-v5-shipped-anchored-loose: the same with a 4x weaker anchor (actor_anchor 0.1)
#   Hopper-v5-shipped-anchored-falling: from the anchored run's 220k checkpoint (critics trained 210k updates on
#                   the held gait, which keeps 3646 nominal but falls on friction x 1.3 as the shipped actor
#                   does), the anchor falling to 0 over 50k actor updates (actor_anchor_updates)
#   Hopper-v5-shipped-finetuned-sticky: stage 2, Hopper-v5-finetuned-sticky's world and settings from
#                   Hopper-v5-shipped-friction1.3's 570k checkpoint (friction x 1.3: 3792, nominal 3408), 300k steps
#   Hopper-v5-shipped-finetuned-stickier: the same with friction x 1.2-1.5 (x 1.0-1.5 loses x 1.3 by 50k)
#   Hopper-v5-shipped-finetuned-sticky-490k: the same as -sticky from the 490k checkpoint, the fastest stage-1
#                   gait on nominal ground (3585; friction x 1.3: 2380)
#   Hopper-v5-shipped-finetuned-narrow: -sticky's start with only the perturbations the bar names: friction
#                   x 1.0-1.35 and the nominal mass (the default actor keeps 88 % on mass x 0.8 untrained)
#   Hopper-v5-shipped-finetuned-delayed: -sticky's start on its stage-1 ground alone (friction x 1.3, nominal
#                   mass) with the random action delay: stage 1's gaits hop 3400-3585 on nominal ground unseen
#   Hopper-v5-td7-finetuned: TD7, started (init_from) from the nominal TD7 run of seed 1 (results/td7.sh 1,
#                   td7-s1; FROM= names another) with Hopper-v5-finetuned-sticky's randomisation and action
#                   history, its policy checkpoints assessed on 10 episodes from the first update; STEPS (200k)
#   Hopper-v5-td7-friction1.3: TD7 from the same start on friction x 1.3 ground only: the first of two stages,
#                   as the shipped Hopper-v5-dr took with TD3 (randomised from a nominal gait, the foot sinking
#                   into sticky ground is rarely learnt); STEPS (200k)
#   Hopper-v5-td7-finetuned-sticky: the second stage, Hopper-v5-td7-finetuned's world and settings started from
#                   that run's 190k checkpoint (its live policy hops on friction x 1.3: 3595, nominal 3271)
#   HalfCheetah-v5: TD7, its published settings, 600k steps; action delay 0-1 steps (held: 1-step delay), and
#                   the actor reads its last command (action_history 1): a 50 ms control period late is a
#                   large lag
#   HalfCheetah-v5-seeing: the same, and the actor also reads its last observation (observation_history 1),
#                   which shows whether the last step was driven by a(t-1) or a(t-2): one change, measured
#                   against the HalfCheetah-v5 run
#   HalfCheetah-v5-seeing-finetuned: that reading, started (init_from, zero weights on the new inputs) from
#                   the HalfCheetah-v5 run's 390k checkpoint (results/snapshot.sh; FROM= names another),
#                   which holds the 1-step delay but falls short on the nominal env; 300k steps
#   HalfCheetah-v5-finetuned: the HalfCheetah-v5 randomisation and action history, started (init_from) from
#                   the nominal TD7 run without value clipping (results/td7.sh 1, td7-noclip-s0: 15750 in detctl eval,
#                   19 % under a 1-step delay; FROM= names another) with its settings; 200k steps
#   HalfCheetah-v5-finetuned-seeing: that run's 90k checkpoint (51 % under a 1-step delay) reading its last
#                   observation from there (observation_history 1, zero weights at the start): with it the actor
#                   can tell whether the last step was driven by its last command, i.e. which delay it is in
#   HalfCheetah-v5-finetuned-assessed: the fine-tuned HalfCheetah's 97k checkpoint, its policy checkpoints assessed
#                   on 10 episodes from the first update (checkpoint_switch_updates 0): a one-episode assessment
#                   under a random delay keeps whichever policy drew delay 0 and scored highest, never the one
#                   whose worst delay is best
#   HalfCheetah-v5-finetuned-delayed: the assessed run's 230k checkpoint (its live policy: 15606 nominal, 68 %
#                   under a 1-step delay), every training episode 1 step late from there: the random 0-1 delay
#                   weighs both worlds alike and the nominal return keeps rising with the delayed one; this
#                   moves the trade towards the delay (candidates every 10k measure both)
#   HalfCheetah-v5-finetuned-telling: the assessed run's 240k checkpoint reading its last two commands and its
#                   last observation (action_history 2, observation_history 1, zero weights on the new inputs):
#                   the step from o(t-1) to o(t) against a(t-1) and a(t-2) tells which delay drives it, so one
#                   actor can act on time under either (the 1-step-late run loses the nominal gait)
# Usage: RUNS_ROOT=$HOME/detctl-runs nohup results/robust.sh Hopper-v5 >> ~/detctl-runs/logs/robust_hopper.log 2>&1 &
#        (STEPS=N before it: a fine-tune's total env steps, its default named above or in its case line;
#        rerun with more to extend. MASS='[lo, hi]' before it: the TD3 Hopper fine-tunes' mass range, [0.75, 1.2]
#        unless the case sets it; empty: the nominal mass)
set -euo pipefail
cd "$(dirname "$0")/.."
CASES="Hopper-v5, Hopper-v5-memoryless, Hopper-v5-sticky, Hopper-v5-friction1.3, Hopper-v5-finetuned,
Hopper-v5-finetuned-sticky, Hopper-v5-finetuned-wide, Hopper-v5-finetuned-seeing, Hopper-v5-td7-finetuned,
Hopper-v5-td7-friction1.3, Hopper-v5-td7-finetuned-sticky, Hopper-v5-shipped-friction1.3,
Hopper-v5-shipped-friction1.3-gentle, Hopper-v5-shipped-nominal,
Hopper-v5-shipped-nominal-long, Hopper-v5-shipped-anchored, Hopper-v5-shipped-anchored-loose, Hopper-v5-shipped-anchored-falling,
Hopper-v5-shipped-finetuned-sticky, Hopper-v5-shipped-finetuned-stickier, Hopper-v5-shipped-finetuned-sticky-490k,
Hopper-v5-shipped-finetuned-narrow, Hopper-v5-shipped-finetuned-delayed,
HalfCheetah-v5, HalfCheetah-v5-seeing, HalfCheetah-v5-seeing-finetuned, HalfCheetah-v5-finetuned,
HalfCheetah-v5-finetuned-seeing, HalfCheetah-v5-finetuned-assessed, HalfCheetah-v5-finetuned-delayed,
HalfCheetah-v5-finetuned-telling"
ROOT=${RUNS_ROOT:-runs/results}
hopper_world() {  # friction range: the Hopper fine-tunes' randomisation; MASS= (empty) keeps the nominal mass
  local mass=${MASS-[0.75, 1.2]}
  echo "randomize={action_delay: [0, 2], friction_scale: $1${mass:+, mass_scale: $mass}}"
}
# TD7's policy checkpoints assessed on 10 episodes from the first update (not 1 until 750k updates)
assessed=(--set checkpoint_switch_updates=0 --set checkpoint_episodes=10)
cheetah_finetune() {  # run name, start checkpoint (FROM= overrides), action delay range, [--set ...]: TD7, STEPS (200k)
  RUN_NAME=$1 exec results/train.sh td7 HalfCheetah-v5 0 --set threads=1 --set total_steps=${STEPS:-200000} \
    --set learning_starts=10000 --set value_clipping=false --set "randomize={action_delay: $3}" \
    --set action_history=1 "${@:4}" --set "init_from=${FROM:-$ROOT/HalfCheetah-v5/$2}"
}
hopper_td7_finetune() {  # run name, default start checkpoint (FROM= overrides), [--set ...]: TD7, STEPS (200k)
  RUN_NAME=$1 exec results/train.sh td7 Hopper-v5 0 --set threads=1 --set total_steps=${STEPS:-200000} \
    --set learning_starts=10000 "${@:3}" --set "init_from=${FROM:-$ROOT/Hopper-v5/$2}"
}
# the TD7 Hopper fine-tunes' randomised world, reading the last two commands, checkpoints assessed
hopper_td7_world=(--set "$(hopper_world '[1.0, 1.5]')" --set action_history=2 "${assessed[@]}")
shipped_finetune() {  # run name, default STEPS, [--set ...]: TD3 from the shipped default actor (FROM= overrides)
  RUN_NAME=$1 exec results/train.sh td3 Hopper-v5 0 --config paper --set threads=1 --set total_steps=${STEPS:-$2} \
    --set learning_starts=10000 --set "init_from=${FROM:-results/actors/Hopper-v5}" "${@:3}"
}
sticky_only=(--set 'randomize={friction_scale: [1.3, 1.3]}')   # the shipped-actor fine-tunes' stage-1 ground
finetune() {  # run name, default start checkpoint (FROM= overrides), default STEPS, friction range, [--set ...]
  RUN_NAME=$1 exec results/train.sh td3 Hopper-v5 0 --config paper --set threads=1 --set total_steps=${STEPS:-$3} \
    --set "init_from=${FROM:-$ROOT/Hopper-v5/$2}" \
    --set "$(hopper_world "$4")" --set action_history=2 \
    "${@:5}"
}
case ${1:?the first argument must be one of $CASES} in
  Hopper-v5) RUN_NAME=td3-drhist-s0 exec results/train.sh td3 Hopper-v5 0 --config paper --set threads=1 \
               --set 'randomize={action_delay: [0, 2], friction_scale: [0.8, 1.4], mass_scale: [0.75, 1.2]}' \
               --set action_history=2 ;;
  Hopper-v5-memoryless) RUN_NAME=td3-dr-s0 exec results/train.sh td3 Hopper-v5 0 --config paper --set threads=1 \
               --set 'randomize={action_delay: [0, 2], friction_scale: [0.8, 1.4], mass_scale: [0.75, 1.2]}' ;;
  Hopper-v5-sticky) RUN_NAME=td3-drhist-sticky-s0 exec results/train.sh td3 Hopper-v5 0 --config paper --set threads=1 \
               --set 'randomize={action_delay: [0, 2], friction_scale: [0.9, 1.5], mass_scale: [0.75, 1.1]}' \
               --set action_history=2 ;;
  Hopper-v5-friction1.3) RUN_NAME=td3-friction1.3-s0 exec results/train.sh td3 Hopper-v5 0 --config paper \
               --set threads=1 --set total_steps=1000000 --set 'randomize={friction_scale: [1.3, 1.3]}' ;;
  Hopper-v5-finetuned) finetune td3-drhist-finetuned-s0 td3-friction1.3-s0/stopped-330244 300000 '[0.8, 1.4]' ;;
  Hopper-v5-finetuned-sticky) finetune td3-drhist-finetuned-sticky-s0 td3-friction1.3-s0/stopped-330244 600000 '[1.0, 1.5]' ;;
  Hopper-v5-finetuned-seeing) finetune td3-drhist-finetuned-seeing-s0 td3-friction1.3-s0/stopped-330244 300000 \
               '[1.0, 1.5]' --set observation_history=1 ;;
  Hopper-v5-shipped-friction1.3) shipped_finetune td3-shipped-friction1.3-s0 300000 "${sticky_only[@]}" --set critic_warmup=20000 ;;
  Hopper-v5-shipped-friction1.3-gentle) shipped_finetune td3-shipped-friction1.3-gentle-s0 300000 "${sticky_only[@]}" \
               --set critic_warmup=50000 --set actor_lr=0.0001 ;;
  Hopper-v5-shipped-anchored) shipped_finetune td3-shipped-anchored-s0 300000 "${sticky_only[@]}" --set critic_warmup=100000 \
               --set actor_anchor=0.4 ;;
  Hopper-v5-shipped-anchored-loose) shipped_finetune td3-shipped-anchored-loose-s0 300000 "${sticky_only[@]}" --set critic_warmup=100000 \
               --set actor_anchor=0.1 ;;
  Hopper-v5-shipped-anchored-falling) FROM=${FROM:-$ROOT/Hopper-v5/td3-shipped-anchored-s0/stopped-220255} \
               shipped_finetune td3-shipped-anchored-falling-s0 300000 "${sticky_only[@]}" --set actor_anchor=0.4 \
               --set actor_anchor_updates=50000 ;;
  Hopper-v5-shipped-nominal) shipped_finetune td3-shipped-nominal-s0 100000 --set critic_warmup=50000 ;;
  Hopper-v5-shipped-nominal-long) shipped_finetune td3-shipped-nominal-long-s0 300000 --set critic_warmup=200000 ;;
  Hopper-v5-shipped-finetuned-sticky) finetune td3-shipped-drhist-finetuned-sticky-s0 \
               td3-shipped-friction1.3-s0/stopped-570100 300000 '[1.0, 1.5]' ;;
  Hopper-v5-shipped-finetuned-stickier) finetune td3-shipped-drhist-finetuned-stickier-s0 \
               td3-shipped-friction1.3-s0/stopped-570100 300000 '[1.2, 1.5]' ;;
  Hopper-v5-shipped-finetuned-sticky-490k) finetune td3-shipped490k-drhist-finetuned-sticky-s0 \
               td3-shipped-friction1.3-s0/stopped-490304 300000 '[1.0, 1.5]' ;;
  Hopper-v5-shipped-finetuned-narrow) MASS='' finetune td3-shipped-drhist-finetuned-narrow-s0 \
               td3-shipped-friction1.3-s0/stopped-570100 300000 '[1.0, 1.35]' ;;
  Hopper-v5-shipped-finetuned-delayed) MASS='' finetune td3-shipped-drhist-finetuned-delayed-s0 \
               td3-shipped-friction1.3-s0/stopped-570100 300000 '[1.3, 1.3]' ;;
  Hopper-v5-finetuned-wide) finetune td3-drhist-finetuned-wide-s0 td3-drhist-finetuned-sticky-s0/stopped-160415 300000 '[0.7, 1.5]' ;;
  Hopper-v5-td7-finetuned) hopper_td7_finetune td7-dr-finetuned-s0 td7-s1/final "${hopper_td7_world[@]}" ;;
  Hopper-v5-td7-friction1.3) hopper_td7_finetune td7-friction1.3-finetuned-s0 td7-s1/final \
               --set 'randomize={friction_scale: [1.3, 1.3]}' ;;
  Hopper-v5-td7-finetuned-sticky) hopper_td7_finetune td7-dr-finetuned-sticky-s0 \
               td7-friction1.3-finetuned-s0/stopped-190025 "${hopper_td7_world[@]}" ;;
  HalfCheetah-v5) RUN_NAME=td7-dr-s0 exec results/train.sh td7 HalfCheetah-v5 0 --set threads=1 \
               --set total_steps=600000 --set 'randomize={action_delay: [0, 1]}' --set action_history=1 ;;
  HalfCheetah-v5-seeing) RUN_NAME=td7-dr-seeing-s0 exec results/train.sh td7 HalfCheetah-v5 0 --set threads=1 \
               --set total_steps=600000 --set 'randomize={action_delay: [0, 1]}' --set action_history=1 \
               --set observation_history=1 ;;
  HalfCheetah-v5-seeing-finetuned) RUN_NAME=td7-dr-seeing-finetuned-s0 exec results/train.sh td7 HalfCheetah-v5 0 \
               --set threads=1 --set total_steps=300000 --set 'randomize={action_delay: [0, 1]}' \
               --set "init_from=${FROM:-$ROOT/HalfCheetah-v5/td7-dr-s0/stopped-390000}" --set action_history=1 \
               --set observation_history=1 ;;
  HalfCheetah-v5-finetuned) cheetah_finetune td7-dr-finetuned-s0 td7-noclip-s0/final '[0, 1]' ;;
  HalfCheetah-v5-finetuned-seeing) cheetah_finetune td7-dr-finetuned-seeing-s0 td7-dr-finetuned-s0/stopped-90000 \
               '[0, 1]' --set observation_history=1 ;;
  HalfCheetah-v5-finetuned-assessed) cheetah_finetune td7-dr-finetuned-assessed-s0 td7-dr-finetuned-s0/stopped-97000 \
               '[0, 1]' "${assessed[@]}" ;;
  HalfCheetah-v5-finetuned-delayed) cheetah_finetune td7-delay1-finetuned-s0 \
               td7-dr-finetuned-assessed-s0/stopped-230000 1 ;;
  HalfCheetah-v5-finetuned-telling) cheetah_finetune td7-dr-finetuned-telling-s0 \
               td7-dr-finetuned-assessed-s0/stopped-240000 '[0, 1]' --set action_history=2 --set observation_history=1 \
               "${assessed[@]}" ;;
  *) echo "the first argument must be one of $CASES" >&2; exit 2 ;;
esac
