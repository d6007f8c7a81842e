<?xml version="1.0" encoding="utf-8"?>
<!-- Stiff case: a GGX gold sphere with alpha 0.002 (n ~ 5e5): a point light's highlight narrower than a pixel. -->
<scene version="3.0.0">
    <integrator type="direct"/>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <float name="near_clip" value="0.01"/>
        <float name="far_clip" value="10000.0"/>
        <transform name="to_world">
            <lookat origin="0, 2.5, 6" target="0, 0.8, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="64"/><integer name="height" value="48"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <bsdf type="diffuse" id="floor_grey"><rgb name="reflectance" value="0.5, 0.5, 0.5"/></bsdf>
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="6"/>
            <translate y="0.0"/>
        </transform>
        <ref id="floor_grey"/>
    </shape>
    <bsdf type="roughconductor" id="mirror_gold">
        <string name="material" value="Au"/>
        <string name="distribution" value="ggx"/>
        <float name="alpha" value="0.002"/>
    </bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 1, 0"/>
        <float name="radius" value="1"/>
        <ref id="mirror_gold"/>
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="2, 5, 3"/>
        <rgb name="intensity" value="40, 40, 40"/>
    </emitter>
</scene>
