# The weak-supervision study's families (issue 19), sourced by weak_study.sh (train and
# evaluate on one machine) and weak_device.sh (train on the GPU, evaluate elsewhere).
#   family_flags NAME   prints the family's --config flags; returns 1 for an unknown NAME
# Each family is one swept value (beta or gamma) over the scripts' SEEDS seeds:
#   vae             configs/vae.py             beta-VAE, beta = 1
#   factor_vae      configs/factor_vae.py      FactorVAE, gamma = 10 (compare_h100's best)
#   ada_gvae_k1     configs/ada_gvae.py        Ada-GVAE, pairs differ in k = 1 factor
#   ada_gvae_krand  configs/ada_gvae.py        Ada-GVAE, k uniform in 1..K-1 per pair
#   ada_ml_vae_k1   configs/ada_ml_vae.py      Ada-ML-VAE, k = 1
family_flags() {
  case "$1" in
    vae) echo "--config=configs/vae.py --config.betas=(1.,)" ;;
    factor_vae) echo "--config=configs/factor_vae.py --config.gammas=(10.,)" ;;
    ada_gvae_k1) echo "--config=configs/ada_gvae.py --config.betas=(1.,) --config.pair_k=1" ;;
    ada_gvae_krand) echo "--config=configs/ada_gvae.py --config.betas=(1.,) --config.pair_k=-1" ;;
    ada_ml_vae_k1) echo "--config=configs/ada_ml_vae.py --config.betas=(1.,) --config.pair_k=1" ;;
    *) return 1 ;;
  esac
}
