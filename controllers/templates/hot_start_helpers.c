/* Hot start of DAQP (corridor-nmpc): the initial working set is read from the QP's dual
   guess (lam < 0: the lower bound active, lam > 0: the upper one; a bound beyond +-1e20 is never
   marked); DAQP's sense flags: 1 active, 2 at the lower bound, 4 immutable (an equality). */
static int corridor_hot_sense(const casadi_real* lam, const casadi_real* lb, const casadi_real* ub,
                              casadi_int i) {
  if (!lam) return 0;
  if (lam[i] < 0 && lb[i] > -1e20) return 3;
  if (lam[i] > 0 && ub[i] < 1e20) return 1;
  return 0;
}
/* 1 when the hot start marked an inequality active (else the cold retries cannot help). */
static int corridor_any_hot(const struct casadi_daqp_data* d) {
  casadi_int i;
  const struct casadi_qp_prob* p_qp = d->prob->qp;
  for (i=0;i<p_qp->nx+p_qp->na;++i) if (d->daqp.sense[i]==1 || d->daqp.sense[i]==3) return 1;
  return 0;
}
/* The cold working set (CasADi's): the equalities only. */
static void corridor_cold_sense(struct casadi_daqp_data* d) {
  casadi_int i;
  const struct casadi_qp_prob* p_qp = d->prob->qp;
  struct casadi_qp_data* d_qp = d->qp;
  for (i=0;i<p_qp->nx;++i) d->daqp.sense[i] = d_qp->lbx[i]==d_qp->ubx[i] ? 5 : 0;
  for (i=0;i<p_qp->na;++i) d->daqp.sense[p_qp->nx+i] = d_qp->lba[i]==d_qp->uba[i] ? 5 : 0;
}
