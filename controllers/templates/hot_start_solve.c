  daqp_solve(&d->res,&d->work);
  if (corridor_hot && d->res.exitflag!=EXIT_OPTIMAL) {  /* not optimal from the hot set: cold */
    d->work.settings = 0;
    free_daqp_workspace(&d->work);
    free_daqp_ldp(&d->work);
    corridor_cold_sense(d);
    d->work.settings = (DAQPSettings*) (&p->settings);
    flag = setup_daqp(&d->daqp,&d->work,&(d->res.setup_time));
    if (flag<0) {
      free_daqp_ldp(&d->work);
      return 1;
    }
    daqp_solve(&d->res,&d->work);
  }
